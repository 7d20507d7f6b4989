import dataclasses
import os
import signal

import numpy as np
import pytest
from pipeline_fakes import FakeHilbert, FakePrior, side_pass

from hfrecon import atomic
from hfrecon.config import load_config
from hfrecon.io.display import CellPicker, colours
from hfrecon.io.sinks import CompositeSink, GridFileSink, NullSink, Sink
from hfrecon.pipeline import ReconPipeline
from hfrecon.workspace import VoxelCloud

CFG = [
    "target.center=[0.0, 0.0, 0.0]",  # no default box since issue 13
    "target.size=[2.0, 2.0, 2.0]",
    "workspace.resolution=0.2",
    "workspace.scene_padding=1.0",
    "prior.min_points=50",
    "output.every=2",
]
N = 5


def _results():
    pipe = ReconPipeline.from_config(
        load_config(overrides=CFG), hilbert=FakeHilbert(), prior=FakePrior()
    )
    return pipe, [pipe.step(f) for f in side_pass(N)]


def _rrd_rows(path):
    """entity path -> the `frame` values of its rows (None for static rows)."""
    from rerun.chunk import RrdReader

    rows = {}
    for chunk in RrdReader(path).store().stream().to_chunks():
        got = rows.setdefault(chunk.entity_path, [])
        n = chunk.to_record_batch().num_rows
        if "frame" in chunk.timeline_names:
            got += chunk.to_record_batch().column("frame").to_pylist()
        else:
            got += [None] * n
    return rows


def _rrd_entities_and_frames(path):
    rows = _rrd_rows(path)
    frames = {f for got in rows.values() for f in got if f is not None}
    return set(rows), frames


def test_rerun_sink_writes_the_entity_tree(tmp_path):
    from hfrecon.io.rerun_sink import RerunSink

    pipe, results = _results()
    path = tmp_path / "run.rrd"
    sink = RerunSink(path, pipe.target, resolution=0.2, display_threshold=0.5)
    for r in results:
        sink.write(r)
    assert not path.exists() and atomic.partial_path(path).exists()
    sink.finish(pipe.finish())
    assert os.listdir(tmp_path) == ["run.rrd"]
    ents, frames = _rrd_entities_and_frames(path)
    want = {
        "/world",
        "/world/target",
        "/world/sonar",
        "/world/measurements/frame",
        "/world/measurements/accumulated/0",
        "/world/occupancy/hilbert",
        "/world/occupancy/prior",
        "/world/occupancy/fused",
        "/world/completion",
        "/world/mesh/fused",
        "/timings/hilbert_update",
        "/timings/crop",
    }
    assert want <= ents
    assert frames == set(range(N))
    from rerun.chunk import RrdReader

    blueprint = RrdReader(path).blueprints()
    assert len(blueprint) == 1  # the default layout travels with the recording
    lines = str(RrdReader(path).store(store=blueprint[0]).summary()).splitlines()
    views = [ln.split()[0] for ln in lines if ln.startswith("/view/") and "ViewContents" not in ln]
    assert len(views) == 2  # the 3D view and the timings time series


def test_rerun_sink_logs_each_output_frame_once(tmp_path):
    from hfrecon.io.rerun_sink import RerunSink

    pipe, results = _results()
    path = tmp_path / "run.rrd"
    sink = RerunSink(path, pipe.target, resolution=0.2, display_threshold=0.5)
    for r in results:
        sink.write(r)
    sink.finish(pipe.finish())
    rows = _rrd_rows(path)
    output_frames = [r.index for r in results if r.grids is not None]
    assert output_frames == [0, 2, 4]
    # the final result replaces the last output frame's outputs instead of a second row at 4
    assert [f for f in rows["/world/occupancy/fused"] if f is not None] == output_frames
    assert [f for f in rows["/world/mesh/fused"] if f is not None] == [N - 1]  # final only
    hidden = [f for f in rows["/world/occupancy/hilbert"] if f is not None]
    assert hidden == [N - 1]
    assert sorted(f for f in rows["/world/sonar"] if f is not None) == list(range(N))
    assert sorted(f for f in rows["/world/measurements/frame"] if f is not None) == list(range(N))
    # static parts once: the target box, the colours and radii of the point layers
    assert rows["/world/target"] == [None]
    assert None in rows["/world/measurements/frame"]
    # the accumulated cloud is stored once: its chunks hold every point exactly once
    from rerun.chunk import RrdReader

    acc = []
    for chunk in RrdReader(path).store().stream().to_chunks():
        if chunk.entity_path.startswith("/world/measurements/accumulated/"):
            col = chunk.to_record_batch().column("Points3D:positions")
            acc += [p for row in col.to_pylist() for p in row]
    want = VoxelCloud(0.2)
    for r in results:
        want.add(r.points_world)
    np.testing.assert_array_equal(np.asarray(acc), want.points().astype(np.float32))


def test_rerun_sink_abort_removes_the_partial(tmp_path):
    from hfrecon.io.rerun_sink import RerunSink

    pipe, results = _results()
    sink = RerunSink(tmp_path / "a.rrd", pipe.target, resolution=0.2)
    sink.write(results[0])
    sink.abort()
    assert os.listdir(tmp_path) == []


def _read_mcap(path):
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    topics = {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, _, msg in reader.iter_decoded_messages():
            assert schema is not None  # every hfrecon channel has a schema
            topics.setdefault(channel.topic, []).append((schema.name, msg))
    return topics


def test_mcap_sink_writes_decodable_foxglove_messages(tmp_path):
    from hfrecon.io.mcap_sink import OCCUPANCY_TOPIC, TOPICS, McapSink

    pipe, results = _results()
    path = tmp_path / "run.mcap"
    sink = McapSink(path, pipe.target, display_threshold=0.5, world_frame="map")
    for r in results:
        sink.write(r)
    assert not path.exists()
    final = pipe.finish()
    sink.finish(final)
    assert final.grids is not None and final.grid is not None and final.mesh is not None
    assert os.listdir(tmp_path) == ["run.mcap"]
    topics = _read_mcap(path)
    grids = {OCCUPANCY_TOPIC.format(name) for name in final.grids}
    assert "/hfrecon/occupancy/fused" in grids
    assert set(topics) == set(TOPICS.values()) | grids
    tf = topics["/tf"]
    assert len(tf) == N and tf[0][0] == "foxglove.FrameTransforms"
    t0 = tf[0][1].transforms[0]
    assert (t0.parent_frame_id, t0.child_frame_id) == ("map", "sonar")
    np.testing.assert_allclose(
        [t0.translation.x, t0.translation.y, t0.translation.z], results[0].frame.origin_world
    )
    name, cloud = topics["/hfrecon/occupancy/fused"][-1]
    assert name == "foxglove.PointCloud"
    assert [f.name for f in cloud.fields] == ["x", "y", "z", "probability"]
    data = np.frombuffer(cloud.data, "<f4").reshape(-1, 4)
    assert np.all(data[:, 3] > 0.5) and np.all(data[:, 3] <= 1.0)
    # one message per output frame (0, 2, 4): the final result replaces frame 4's
    stamps = [
        m.timestamp.seconds * 10**9 + m.timestamp.nanos
        for _, m in topics["/hfrecon/occupancy/fused"]
    ]
    assert stamps == [results[i].frame.stamp_ns for i in (0, 2, 4)]
    assert len(topics["/hfrecon/mesh"]) == 3  # the mesh on every output frame
    picked, _ = CellPicker(0.5)(final.grids["fused"], final.grid)
    np.testing.assert_array_equal(data[:, :3], picked)  # the last message is the final result
    tri = topics["/hfrecon/mesh"][-1][1].entities[0].triangles[0]
    assert len(tri.indices) == 3 * len(final.mesh.faces)
    assert len(tri.points) == len(final.mesh.vertices)


def test_grid_file_sink_npz_contents(tmp_path):
    pipe, results = _results()
    sink = CompositeSink(
        {
            "files": GridFileSink(
                tmp_path / "a.npz", tmp_path / "a.ply", pipe.workspace, mesher=pipe.mesher
            )
        }
    )
    for r in results:
        sink.write(r)
    final = pipe.finish()
    sink.finish(final)
    assert final.grid is not None
    assert sorted(os.listdir(tmp_path)) == ["a.npz", "a.ply", "a.scene.ply"]
    z = np.load(tmp_path / "a.npz")
    shape = tuple(z["shape"])
    assert shape == final.grid.shape
    for k in ("hilbert", "prior", "fused"):
        assert z[k].shape == shape and z[k].dtype == np.float32
        assert z[k].min() >= 0 and z[k].max() <= 1
    assert z["target_mask"].dtype == bool and z["target_mask"].shape == shape
    np.testing.assert_array_equal(z["origin"], final.grid.origin)
    np.testing.assert_array_equal(z["target_size"], [2.0, 2.0, 2.0])


def test_atomic_writes_leave_no_partial(tmp_path):
    atomic.write_json(tmp_path / "a.json", {"x": np.float32(1.5), "y": np.arange(2)})
    atomic.write_npz(tmp_path / "b.npz", {"g": np.ones(3)})
    assert sorted(os.listdir(tmp_path)) == ["a.json", "b.npz"]
    assert (tmp_path / "a.json").read_text().count("1.5") == 1


def test_interrupt_removes_registered_partials(tmp_path):
    kept = tmp_path / "done.txt"
    atomic.write_text(kept, "complete")
    stream = atomic.begin_partial(tmp_path / "x.rrd")
    stream.write_bytes(b"half")
    before = signal.getsignal(signal.SIGTERM)
    with pytest.raises(atomic.Terminated), atomic.interrupts_remove_partials():
        os.kill(os.getpid(), signal.SIGTERM)
    assert os.listdir(tmp_path) == ["done.txt"]
    assert signal.getsignal(signal.SIGTERM) == before  # the handler is put back


class _Recorder:
    def __init__(self, name, calls):
        self.name, self.calls = name, calls

    def write(self, result):
        self.calls.append((self.name, "write", result.index))

    def finish(self, final):
        self.calls.append((self.name, "finish", final.index))

    def abort(self):
        self.calls.append((self.name, "abort", None))


def test_composite_sink_calls_every_sink_in_order_and_times_them():
    pipe, results = _results()
    calls = []
    sink = CompositeSink({"a": _Recorder("a", calls), "b": _Recorder("b", calls)})
    assert isinstance(sink, Sink) and isinstance(NullSink(), Sink)
    sink.write(results[0])
    sink.finish(results[1])
    sink.abort()
    assert calls == [
        ("a", "write", 0), ("b", "write", 0), ("a", "finish", 1), ("b", "finish", 1),
        ("a", "abort", None), ("b", "abort", None),
    ]  # fmt: skip
    assert set(sink.timings_s) == {"a", "b"} and all(t > 0 for t in sink.timings_s.values())


def test_colours_ramp_ends():
    c = colours(np.array([0.0, 1.0, 0.5]))
    assert c.dtype == np.uint8
    np.testing.assert_array_equal(c[0], [68, 1, 84])
    np.testing.assert_array_equal(c[1], [253, 231, 37])
    np.testing.assert_array_equal(c[2], [33, 145, 140])


@pytest.mark.slow
def test_rrd_within_four_times_the_log_on_the_side_pass(tmp_path):
    # issue 13: 57 MB for the 5.4 MB side-pass log before; the default settings, as a user runs it
    from pathlib import Path

    from hfrecon.cli import run

    log = Path(__file__).parents[1] / "sample_logs" / "side_pass.mcap"
    target = log.with_name("side_pass.target.toml")
    argv = ["process", str(log), "-p", str(target), "--no-mcap", "--out", str(tmp_path / "r")]
    assert run(argv) == 0
    rrd = tmp_path / "r" / "side_pass.rrd"
    assert rrd.stat().st_size <= 4 * log.stat().st_size
    from rerun.chunk import RrdReader

    ents = {c.entity_path for c in RrdReader(rrd).store().stream().to_chunks()}
    assert {"/world/occupancy/fused", "/world/mesh/fused", "/world/occupancy/hilbert"} <= ents


def test_mcap_mesh_bytes_equal_the_sdk_encoding():
    from foxglove.messages import SceneUpdate

    from hfrecon.io.mcap_sink import mesh_entity, mesh_update
    from hfrecon.types import Mesh

    rng = np.random.default_rng(0)  # no zero coordinate: the SDK leaves zero fields out
    mesh = Mesh(rng.uniform(0.1, 2.0, (50, 3)), rng.integers(1, 50, (30, 3)))
    sdk = SceneUpdate(entities=[mesh_entity(123_456_789_012, "map", mesh)]).encode()
    assert mesh_update(123_456_789_012, "map", mesh) == sdk
    empty = Mesh(np.zeros((0, 3)), np.zeros((0, 3), np.int64))
    assert (
        mesh_update(5, "map", empty)
        == SceneUpdate(entities=[mesh_entity(5, "map", empty)]).encode()
    )


def test_mcap_sink_logs_an_unchanged_output_once(tmp_path):
    from hfrecon.io.mcap_sink import McapSink

    pipe, results = _results()
    out = [r for r in results if r.grids is not None]
    assert len(out) >= 2
    # a later output frame whose outputs did not change
    repeat = [out[0], dataclasses.replace(out[0], index=out[1].index, frame=out[1].frame)]
    path = tmp_path / "run.mcap"
    sink = McapSink(path, pipe.target, display_threshold=0.5, world_frame="map")
    for r in repeat:
        sink.write(r)
    sink.finish(repeat[1])
    topics = _read_mcap(path)
    assert len(topics["/hfrecon/mesh"]) == 1 and len(topics["/hfrecon/occupancy/fused"]) == 1
    assert len(topics["/tf"]) == 2  # per-frame data is still logged every frame


def test_cell_picker_centres_are_the_grid_centres():
    from hfrecon.types import GridSpec

    spec = GridSpec(np.array([-3.123, 2.05, -20.31]), 0.1, (17, 12, 8))
    grid = np.random.default_rng(0).random(spec.shape).astype(np.float32)
    centres, p = CellPicker(0.5)(grid, spec)
    sel = grid.ravel() > 0.5
    np.testing.assert_array_equal(centres, spec.centres().astype(np.float32)[sel])
    np.testing.assert_array_equal(p, grid.ravel()[sel])


class _Beside(_Recorder):
    """A sink whose finish runs on a thread of its own (as the grid files' does)."""

    finish_beside = True

    def __init__(self, name, calls, fail=False):
        super().__init__(name, calls)
        self.fail, self.thread = fail, None

    def finish(self, final):
        import threading

        self.thread = threading.get_ident()
        super().finish(final)
        if self.fail:
            raise OSError("disk full")


def test_a_beside_sink_finishes_on_its_own_thread_and_its_error_is_raised_after_all_finished():
    import threading

    pipe, results = _results()
    calls = []
    files = _Beside("files", calls)
    sink = CompositeSink({"a": _Recorder("a", calls), "files": files})
    sink.finish(results[1])
    assert sorted(calls) == [("a", "finish", 1), ("files", "finish", 1)]
    assert files.thread is not None and files.thread != threading.get_ident()
    calls.clear()
    failing = CompositeSink({"a": _Recorder("a", calls), "files": _Beside("files", calls, True)})
    with pytest.raises(OSError, match="disk full"):
        failing.finish(results[1])
    assert ("a", "finish", 1) in calls  # the other sink still finished
    only = _Beside("only", calls)
    CompositeSink({"only": only}).finish(results[1])  # alone: nothing to overlap with
    assert only.thread == threading.get_ident()


def test_npz_bytes_equal_one_zipfile_pass():
    import io
    import zipfile

    rng = np.random.default_rng(0)
    arrays = {
        "g": np.where(rng.random((60, 40, 30)) < 0.7, 0.5, rng.random((60, 40, 30))).astype("f4"),
        "mask": rng.random((60, 40, 30)) < 0.1,
        "empty": np.zeros(0),
        "scalar": np.float64(0.1),
    }
    for level in (1, 6):
        buf = io.BytesIO()
        with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED, compresslevel=level) as zf:
            for name, value in arrays.items():
                with zf.open(f"{name}.npy", "w", force_zip64=True) as f:
                    np.lib.format.write_array(f, np.asanyarray(value), allow_pickle=False)
        assert atomic.npz_bytes(arrays, level) == buf.getvalue()
    z = np.load(io.BytesIO(atomic.npz_bytes(arrays)))
    np.testing.assert_array_equal(z["g"], arrays["g"])
