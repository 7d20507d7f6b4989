"""The sinks' finish made ahead (issue 18, eighteenth session: the last serial step after the
final tie order). With `output.threads` the pipeline hands the sinks the final result's parts as
soon as each exists (`CompositeSink.prepare`, `io.final_ahead`): the grid files' PLYs are written
as partial files and the viewers pick the final layers' cells before the tie order ends; the
files are the same bytes as the inline run's."""

from __future__ import annotations

import threading

import numpy as np
import pytest
from pipeline_fakes import FakeHilbert, FakePrior, grid_files, side_pass
from test_pipeline_overlap import SMALL

from hfrecon import final_mesh, tie_ahead
from hfrecon.config import load_config
from hfrecon.io import sinks as sinks_module
from hfrecon.io.display import CellPicker
from hfrecon.io.final_ahead import Picks
from hfrecon.io.sinks import CompositeSink, GridFileSink
from hfrecon.pipeline import ReconPipeline

WAIT_S = 30.0  # how long the final tie order waits for the PLYs to be written ahead
REAL = tie_ahead.order_ties, sinks_module.write_partial, CellPicker.pick


def _run(tmp_path, monkeypatch, threads: bool, hold: bool):
    """(the events in order, the files' bytes, the final result, the picks after the order)
    of a run into the viewers and the grid files; with `hold`, the final tie order waits
    (WAIT_S at most) until both PLYs' partial files are written, then for the viewers' parts
    made ahead (their finish does not wait for them)."""
    from hfrecon.io.mcap_sink import McapSink
    from hfrecon.io.rerun_sink import RerunSink

    cfg = load_config(overrides=[*SMALL, f"output.threads={str(threads).lower()}"])
    pipe = ReconPipeline.from_config(cfg, hilbert=FakeHilbert(), prior=FakePrior())
    out = tmp_path / str(threads)
    paths, files = grid_files(pipe, out)
    viewers = {
        "rerun": RerunSink(out / "t.rrd", pipe.target, resolution=0.2),
        "mcap": McapSink(paths[3], pipe.target),
    }
    sinks = CompositeSink(viewers | {"files": files})
    real_order, real_write, real_pick = REAL
    events, picks, plys, ended = [], [], threading.Event(), threading.Event()

    def write_partial(path, data):
        real_write(path, data)
        if str(path).endswith(".ply"):
            events.append(f"{path.name} written")
            if sum(e.endswith(".ply written") for e in events) == 2:
                plys.set()

    def order_ties(*a, **k):
        out = real_order(*a, **k)
        if hold:
            plys.wait(WAIT_S)
            for sink in viewers.values():  # their parts made ahead, started before the PLYs
                ahead = getattr(sink, "_ahead", None)
                if ahead is not None:
                    ahead.join()
        events.append("order ends")
        ended.set()
        return out

    def pick(self, grid, spec):
        if ended.is_set():
            picks.append(grid)
        return real_pick(self, grid, spec)

    monkeypatch.setattr(tie_ahead, "order_ties", order_ties)
    monkeypatch.setattr(sinks_module, "write_partial", write_partial)
    monkeypatch.setattr(CellPicker, "pick", pick)
    final = []
    monkeypatch.setattr(
        sinks, "finish", lambda r: (final.append(r), CompositeSink.finish(sinks, r))
    )
    pipe.run(side_pass(12), sinks)
    assert final and final[0].grids is not None
    return events, [p.read_bytes() for p in paths], final[0], picks


def test_the_plys_and_the_viewers_picks_are_made_before_the_tie_order_ends(tmp_path, monkeypatch):
    events0, want, final0, _ = _run(tmp_path, monkeypatch, threads=False, hold=False)
    assert events0[0] == "order ends"  # inline: the PLYs in the finish, after the order
    events, got, final, picks = _run(tmp_path, monkeypatch, threads=True, hold=True)
    assert events == ["t.fused.ply written", "t.scene.ply written", "order ends"]
    assert got == want  # fused.npz, fused.ply, scene.ply, .mcap: the same bytes
    assert final.grids is not None
    # no final layer is picked in the finish (a held-back output frame's may be)
    assert not any(g is f for g in picks for f in final.grids.values())
    assert np.array_equal(final.grids["fused"], final0.grids["fused"])


def _grid(seed: int) -> np.ndarray:
    return np.random.default_rng(seed).random((6, 5, 4)).astype(np.float32)


def test_picks_made_ahead_are_handed_out_only_for_the_same_cells_and_bits():
    from hfrecon.types import GridSpec

    spec = GridSpec(origin=np.zeros(3), resolution=0.2, shape=(6, 5, 4))
    made = []

    def derive(centres, p, idx, spec):
        made.append(len(idx))
        return centres.copy(), p.copy(), idx.copy()

    picks = Picks(CellPicker(0.5), derive)
    grid = _grid(0)
    picks.add(grid, spec)
    lowered = grid.copy()
    lowered[grid < 0.5] *= 0.5  # the tie order's kind of change: only cells below the level
    for same in (grid, lowered):
        assert picks.get(same, spec) is picks._made[0].made
    assert len(made) == 1
    nudged = grid.copy()
    nudged[np.unravel_index(int(np.argmax(grid)), grid.shape)] = np.nextafter(grid.max(), 2)
    raised = grid.copy()
    raised[np.unravel_index(int(np.argmin(grid)), grid.shape)] = 0.9  # one cell more picked
    other = GridSpec(origin=np.ones(3), resolution=0.2, shape=(6, 5, 4))
    for g, s in ((nudged, spec), (raised, spec), (grid, other)):
        got = picks.get(g, s)
        want = CellPicker(0.5).pick(g, s)
        assert all(np.array_equal(a, b) for a, b in zip(got, want, strict=True))
    assert len(made) == 4  # each made again


@pytest.mark.parametrize("where", ["plys", "meshes"])
def test_plys_written_ahead_are_removed_when_the_finish_fails(tmp_path, monkeypatch, where):
    from hfrecon.errors import OutputError

    cfg = load_config(overrides=[*SMALL, "output.threads=true"])
    pipe = ReconPipeline.from_config(cfg, hilbert=FakeHilbert(), prior=FakePrior())
    files = GridFileSink(
        tmp_path / "t.fused.npz", tmp_path / "t.fused.ply", pipe.workspace,
        mesher=final_mesh.for_files(pipe),
    )  # fmt: skip
    sinks = CompositeSink({"files": files})

    def boom(*a, **k):
        raise OutputError("disk full")

    if where == "plys":  # the finish fails after `ahead` wrote the PLYs
        monkeypatch.setattr(sinks_module, "commit_written", boom)
    else:  # `ahead` itself fails: the finish writes the PLYs, then fails in its npz
        monkeypatch.setattr(GridFileSink, "_scene", boom)
        monkeypatch.setattr(sinks_module, "npz_bytes", boom)
    with pytest.raises(OutputError):
        pipe.run(side_pass(12), sinks)
    assert sorted(p.name for p in tmp_path.iterdir()) == []


def test_an_npz_begun_ahead_is_completed_to_the_same_bytes(tmp_path):
    from hfrecon import atomic
    from hfrecon.io.final_ahead import write_prefix

    rng = np.random.default_rng(1)
    arrays = {
        "a": rng.random((20, 30, 7)).astype(np.float32),
        "b": np.full((40, 40), 0.5, np.float32),
        "c": np.arange(3.0),
    }
    first = {n: arrays[n] for n in ("a", "b")}
    streams = {n: (a, atomic.npy_deflated(a)) for n, a in first.items()}
    path = tmp_path / "x.npz"
    prefix = write_prefix(path, first, streams)
    assert prefix is not None and not path.exists()
    tmp = atomic.partial_path(path)
    assert tmp.read_bytes() == prefix.data and 0 < len(prefix.data)
    whole = atomic.npz_bytes(arrays)
    other = atomic.npz_bytes({"b": arrays["b"], "a": arrays["a"], "c": arrays["c"]})
    assert not prefix.extend(path, other) and tmp.read_bytes() == prefix.data  # untouched
    assert prefix.extend(path, whole) and tmp.read_bytes() == whole
    atomic.commit_written([path])
    assert path.read_bytes() == whole and not tmp.exists()
    with np.load(path) as z:
        assert all(np.array_equal(z[n], a) for n, a in arrays.items())
    copy = {"a": arrays["a"].copy()}  # not the very array deflated: nothing written
    assert write_prefix(tmp_path / "y.npz", copy, streams) is None
    assert not atomic.partial_path(tmp_path / "y.npz").exists()
