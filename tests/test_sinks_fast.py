"""Issue 18's faster sinks keep their outputs: the viewers' visible cells and normals are the
cells and bits of the definitions they replace, the grid files are renamed together (none on an
error), and the MCAP's messages do not depend on its zstd level."""

import os

import numpy as np
import pytest
from pipeline_fakes import FakeHilbert, FakePrior, side_pass
from scipy import ndimage

from hfrecon import atomic
from hfrecon.config import load_config
from hfrecon.errors import OutputError
from hfrecon.io.display import CellPicker, surface_cells, vertex_normals
from hfrecon.io.sinks import GridFileSink
from hfrecon.pipeline import ReconPipeline
from hfrecon.types import GridSpec, Mesh

CFG = [
    "target.center=[0.0, 0.0, 0.0]",
    "target.size=[2.0, 2.0, 2.0]",
    "workspace.resolution=0.2",
    "workspace.scene_padding=1.0",
    "prior.min_points=50",
    "output.every=2",
]


def _eroded_surface(grid, threshold):
    """The definition: picked cells less `binary_erosion(picked, border_value=0)`."""
    occupied = grid.ravel() > threshold
    inner = np.asarray(ndimage.binary_erosion(grid > threshold, border_value=0), bool).ravel()
    return (occupied & ~inner)[occupied]


@pytest.mark.parametrize("fill", [0.2, 0.6, 0.9, 1.0])
def test_surface_cells_are_the_picked_cells_the_erosion_keeps(fill):
    rng = np.random.default_rng(int(fill * 10))
    spec = GridSpec(np.array([1.5, -2.0, 0.25]), 0.1, (9, 7, 11))
    grid = (rng.random(spec.shape) < fill).astype(np.float32) * rng.uniform(0.6, 1.0, spec.shape)
    grid[3:7, 2:6, 4:9] = 0.95  # a solid block: its interior is hidden
    centres, p, idx = CellPicker(0.5).pick(grid, spec)
    np.testing.assert_array_equal(idx, np.flatnonzero(grid.ravel() > 0.5))
    keep = surface_cells(spec.shape, idx)
    np.testing.assert_array_equal(keep, _eroded_surface(grid, 0.5))
    assert (~keep).any()  # the block's interior
    if fill == 1.0:  # every cell picked: only the grid's own border is the surface
        assert keep.sum() == grid.size - 7 * 5 * 9
    np.testing.assert_array_equal(centres, CellPicker(0.5)(grid, spec)[0])


def test_surface_cells_of_nothing_picked():
    assert surface_cells((3, 4, 5), np.zeros(0, np.int64)).shape == (0,)


def test_display_normals_are_the_cross_product_definition_bit_for_bit():
    rng = np.random.default_rng(3)
    v = rng.normal(size=(400, 3)) * 7.0
    f = rng.integers(0, 400, size=(1500, 3))
    f[:5, 1] = f[:5, 0]  # degenerate faces: zero normals
    got = vertex_normals(Mesh(v, f))
    n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    out = np.stack(
        [np.bincount(f.ravel(), np.repeat(n[:, d], 3), minlength=len(v)) for d in range(3)], 1
    )
    norm = np.linalg.norm(out, axis=1, keepdims=True)
    want = (out / np.where(norm > 0, norm, 1.0)).astype(np.float32)
    assert got.dtype == np.float32
    np.testing.assert_array_equal(got, want)


def test_written_partials_appear_together_on_commit(tmp_path):
    a, b = tmp_path / "a.bin", tmp_path / "b.bin"
    atomic.write_partial(a, b"one")
    atomic.write_partial(b, b"two")
    assert sorted(os.listdir(tmp_path)) == ["a.bin.partial", "b.bin.partial"]
    atomic.commit_written([a, b])
    assert sorted(os.listdir(tmp_path)) == ["a.bin", "b.bin"]
    assert a.read_bytes() == b"one" and b.read_bytes() == b"two"


def test_a_failed_commit_leaves_no_partial(tmp_path):
    a, b = tmp_path / "a.bin", tmp_path / "b.bin"
    atomic.write_partial(a, b"one")
    with pytest.raises(OutputError, match="b.bin"):
        atomic.commit_written([a, b])  # b's partial was never written
    assert os.listdir(tmp_path) == ["a.bin"]  # a was complete and renamed; nothing half-written
    with atomic.interrupts_remove_partials():
        pass
    assert os.listdir(tmp_path) == ["a.bin"]


def test_write_partial_into_a_missing_folder_is_an_output_error(tmp_path):
    with pytest.raises(OutputError, match="cannot write"):
        atomic.write_partial(tmp_path / "no" / "a.bin", b"x")


def _final():
    pipe = ReconPipeline.from_config(
        load_config(overrides=CFG), hilbert=FakeHilbert(), prior=FakePrior()
    )
    for f in side_pass(5):
        pipe.step(f)
    return pipe, pipe.finish()


@pytest.mark.parametrize("where", ["npz", "meshes", "interrupt"])
def test_grid_files_failing_anywhere_leave_no_file(tmp_path, monkeypatch, where):
    import time

    from hfrecon.io import sinks

    pipe, final = _final()
    real = sinks.npz_bytes

    def boom(*a, **k):
        raise OutputError("disk full")

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    def slow_npz(*a, **k):  # the npz is still being deflated when the interrupt comes
        time.sleep(0.3)
        return real(*a, **k)

    if where == "npz":
        monkeypatch.setattr(sinks, "npz_bytes", boom)
    else:
        monkeypatch.setattr(GridFileSink, "_meshes", boom if where == "meshes" else interrupted)
        monkeypatch.setattr(sinks, "npz_bytes", slow_npz)
    sink = GridFileSink(tmp_path / "a.npz", tmp_path / "a.ply", pipe.workspace, mesher=pipe.mesher)
    with pytest.raises(KeyboardInterrupt if where == "interrupt" else OutputError):
        sink.finish(final)
    assert os.listdir(tmp_path) == []


def test_grid_files_are_what_one_file_at_a_time_wrote(tmp_path):
    from hfrecon.io.ply import write_ply
    from hfrecon.meshing import vertex_normals as mesh_normals

    pipe, final = _final()
    sink = GridFileSink(tmp_path / "a.npz", tmp_path / "a.ply", pipe.workspace, mesher=pipe.mesher)
    sink.finish(final)
    assert sorted(os.listdir(tmp_path)) == ["a.npz", "a.ply", "a.scene.ply"]
    assert final.grid is not None
    target, scene = sink._meshes(final, pipe.workspace.target_mask(final.grid))
    write_ply(tmp_path / "t.ply", target, mesh_normals(target), comment="hfrecon target mesh")
    write_ply(tmp_path / "s.ply", scene, comment="hfrecon scene mesh (target cut out)")
    assert (tmp_path / "t.ply").read_bytes() == (tmp_path / "a.ply").read_bytes()
    assert (tmp_path / "s.ply").read_bytes() == (tmp_path / "a.scene.ply").read_bytes()


def test_mcap_messages_do_not_depend_on_the_zstd_level(tmp_path):
    from mcap.reader import make_reader

    from hfrecon.io.mcap_sink import McapSink

    pipe = ReconPipeline.from_config(
        load_config(overrides=CFG), hilbert=FakeHilbert(), prior=FakePrior()
    )
    results = [pipe.step(f) for f in side_pass(5)]
    final = pipe.finish()
    got = {}
    for level in (1, 3):
        path = tmp_path / f"l{level}.mcap"
        sink = McapSink(path, pipe.target, zstd_level=level)
        for r in results:
            sink.write(r)
        sink.finish(final)
        with open(path, "rb") as f:
            got[level] = [
                (c.topic, m.log_time, m.data) for _, c, m in make_reader(f).iter_messages()
            ]
    assert len(got[1]) > len(results) and got[1] == got[3]
