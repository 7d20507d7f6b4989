import dataclasses

import numpy as np
import pytest
from pipeline_fakes import FakeHilbert, FakePrior, side_pass

from hfrecon.config import load_config
from hfrecon.errors import ConfigError, InputError
from hfrecon.geometry import TargetFrame
from hfrecon.io.sinks import CompositeSink, NullSink
from hfrecon.pipeline import PriorSchedule, ReconPipeline
from hfrecon.types import Frame, FrameResult, GridSpec
from hfrecon.workspace import VoxelCloud, Workspace

TARGET = ["target.center=[0, 0, 0]", "target.size=[2.0, 2.0, 2.0]"]
SMALL = TARGET + [
    "workspace.resolution=0.2",
    "workspace.margin=0.2",
    "workspace.scene_padding=1.0",
    "prior.min_points=50",
    "meshing.min_component_faces=0",
    # the seed's fusion, so the expected grids are exact products (the default adds the mirror)
    "fusion.rule=product",
    'fusion.experts=["hilbert", "prior"]',
    "meshing.ridge=false",  # the written grid is the fused one itself (the default thins it)
    # the fake maps are untempered: the fusion reads the experts as written (the default reads
    # them at weight hilbert.temperature = 4, tests/test_expert_calibration.py)
    "fusion.hilbert_weight=1",
    "fusion.mirror_weight=1",
]


def _pipe(*extra) -> tuple[ReconPipeline, FakePrior]:
    cfg = load_config(overrides=SMALL + list(extra))
    fake = FakePrior()
    return ReconPipeline.from_config(cfg, hilbert=FakeHilbert(), prior=fake), fake


def _grids(r: FrameResult) -> tuple[dict[str, np.ndarray], GridSpec]:
    """The grids of an output step (which has them)."""
    assert r.grids is not None and r.grid is not None
    return r.grids, r.grid


def test_workspace_lattice_keeps_the_target_cells_while_growing():
    target = TargetFrame.from_pose((1, 2, 3), (0, 0, 30), (4, 2, 1))
    ws = Workspace(target=target, resolution=0.25, margin=0.5, scene_padding=2.0)
    tspec = ws.target_spec()
    assert ws.spec().shape == tspec.shape  # nothing seen yet
    np.testing.assert_array_equal(ws.spec().origin, tspec.origin)
    ws.observe(np.array([[1.0, 2.0, -10.0], [30.0, 2.0, 3.0]]))  # far points clip to padding
    spec = ws.spec()
    lo, hi = ws.bounds
    np.testing.assert_allclose(spec.lower[2], lo[2])
    np.testing.assert_allclose(spec.upper[0], hi[0])
    sl = ws.target_slices(spec)
    corner = spec.origin + spec.resolution * np.array([s.start for s in sl])
    np.testing.assert_allclose(corner, tspec.origin)
    mask = ws.target_mask(spec)
    assert mask.shape == spec.shape and mask[sl].any() and not np.delete(mask, sl[2], 2).any()
    c = spec.centres()[mask.ravel()]
    assert np.all(ws.target.inside(c, 0.5))


def test_voxel_cloud_keeps_one_point_per_voxel_in_arrival_order():
    vc = VoxelCloud(1.0)
    fresh = vc.add(np.array([[0.5, 0.5, 0.5], [0.2, 0.1, 0.9], [1.5, 0.0, 0.0]]))
    np.testing.assert_array_equal(fresh, [[0.5, 0.5, 0.5], [1.5, 0.0, 0.0]])
    assert len(vc.add(np.array([[0.9, 0.9, 0.9], [-0.5, 0, 0]]))) == 1
    assert len(vc) == 3
    np.testing.assert_array_equal(vc.points()[-1], [-0.5, 0, 0])


def test_prior_schedule():
    cfg = load_config(overrides=["prior.min_points=100", "prior.regrow_fraction=0.5"])
    s = PriorSchedule.from_config(cfg.prior, cfg.fusion)
    assert not s.due(99, None)
    assert s.due(100, None)
    assert not s.due(149, 100)
    assert s.due(150, 100)
    assert s.grid_resolution == cfg.fusion.prior_resolution
    assert not dataclasses.replace(s, min_points=1, regrow_fraction=0.0).due(10, 10)


def test_step_crops_updates_and_outputs_on_the_cadence():
    pipe, prior = _pipe("output.every=4", "workspace.max_range=6.3")
    frames = side_pass(9)
    results = [pipe.step(f) for f in frames]
    assert [r.grids is not None for r in results] == [i % 4 == 0 for i in range(9)]
    for f, r in zip(frames, results, strict=True):
        assert np.all(np.linalg.norm(r.points_world - f.origin_world, axis=1) <= 6.3)
        assert np.all(pipe.workspace.inside(r.points_world))
    assert isinstance(pipe.hilbert, FakeHilbert) and pipe.hilbert.updates == 9
    assert pipe.counts["points_kept"] < pipe.counts["points_in"]
    r = results[8]
    grids, spec = _grids(r)
    assert set(grids) == {"hilbert", "prior", "fused"}
    assert {g.shape for g in grids.values()} == {spec.shape}
    n = pipe.schedule.num_samples
    assert r.mesh is not None and r.completion_world is not None
    assert len(r.mesh.faces) > 0 and r.completion_world.shape == (n, 3)


def test_prior_runs_on_regrowth_and_at_the_end():
    pipe, prior = _pipe("prior.regrow_fraction=1.0", "output.every=1")
    ran = [pipe.step(f).prior_ran for f in side_pass(12)]
    n_runs = sum(ran)
    assert ran[0] and 1 < n_runs < 12  # first once >= min_points, then on doubling only
    assert pipe.prior_state is not None
    assert prior.encodes == n_runs == pipe.prior_state.runs
    grew = len(pipe.target_cloud) > pipe.prior_state.n_points
    assert pipe.finish().prior_ran == grew
    assert pipe.prior_state.n_points == len(pipe.target_cloud)


def test_fused_is_the_product_in_the_box_and_hilbert_outside():
    pipe, _ = _pipe()
    for f in side_pass(6):
        pipe.step(f)
    final = pipe.finish()
    g, spec = _grids(final)
    mask = pipe.workspace.target_mask(spec)
    assert 0 < mask.sum() < mask.size
    np.testing.assert_allclose(g["fused"][mask], g["hilbert"][mask] * g["prior"][mask], rtol=1e-6)
    np.testing.assert_array_equal(g["fused"][~mask], g["hilbert"][~mask])
    assert np.all(g["prior"][~mask] <= 0.1)


def test_poe_rule_and_prior_before_its_first_run_is_left_out():
    pipe, _ = _pipe("fusion.rule=poe", "prior.min_points=100000", "output.every=1")
    r = pipe.step(side_pass(1)[0])
    assert pipe.prior_state is None
    grids, _ = _grids(r)
    np.testing.assert_array_equal(grids["prior"], 0.5)
    np.testing.assert_array_equal(grids["fused"], grids["hilbert"])


def test_mirror_expert_joins_when_listed():
    calls = []

    def fake_mirror(hilbert_map, spec, target, normal, offset):
        calls.append((spec.shape, tuple(normal), offset))
        return np.full(spec.shape, 0.5, np.float32)

    cfg = load_config(overrides=SMALL + ['fusion.experts=["hilbert", "prior", "mirror"]'])
    pipe = ReconPipeline.from_config(
        cfg, hilbert=FakeHilbert(), prior=FakePrior(), mirror=fake_mirror
    )
    r = pipe.step(side_pass(1)[0])
    assert calls == [(pipe.workspace.target_spec().shape, (0.0, 1.0, 0.0), 0.0)]
    grids, spec = _grids(r)
    mask = pipe.workspace.target_mask(spec)
    want = grids["hilbert"] * grids["prior"] * 0.5
    np.testing.assert_allclose(grids["fused"][mask], want[mask], rtol=1e-6)


def test_unknown_rule_fails_in_the_config():
    valid = "'product', 'poe', 'poe_x_prior' or 'counts_x_fused'"
    with pytest.raises(ConfigError, match=f"fusion.rule.*{valid}"):
        load_config(overrides=["fusion.rule=max"])


def test_same_input_gives_identical_grids():
    outs = []
    for _ in range(2):
        pipe, _ = _pipe()
        for f in side_pass(5):
            pipe.step(f)
        outs.append(pipe.finish().grids)
    for k in outs[0]:
        np.testing.assert_array_equal(outs[0][k], outs[1][k])


class _Recorder(NullSink):
    def __init__(self, fail_at=None):
        self.written, self.finished, self.aborted, self.fail_at = [], None, False, fail_at

    def write(self, result):
        if result.index == self.fail_at:
            raise KeyboardInterrupt
        self.written.append(result.index)

    def finish(self, final):
        self.finished = final

    def abort(self):
        self.aborted = True


def test_run_feeds_every_sink_then_the_final_result():
    pipe, _ = _pipe("output.every=3")
    rec = _Recorder()
    sinks = CompositeSink({"rec": rec, "null": NullSink()})
    report = pipe.run(side_pass(7), sinks, max_frames=5)
    assert rec.written == [0, 1, 2, 3, 4] and report.frames == 5
    assert rec.finished is not None and rec.finished.grids is not None and not rec.aborted
    assert report.log_duration_s == pytest.approx(0.4)
    assert report.real_time_factor > 0 and "hilbert_update" in report.timings_s
    assert set(sinks.timings_s) == {"rec", "null"}


class _FinalOnly(_Recorder):
    reads_frames = False  # as the grid files: only the final result is read


@pytest.mark.parametrize("every", [1, 3, 100])
def test_sinks_that_read_no_frames_get_the_same_final_result_from_one_prior_run(every):
    runs = {}
    for sink in (_Recorder(), _FinalOnly()):
        pipe, prior = _pipe("prior.regrow_fraction=1.0", f"output.every={every}")
        pipe.run(side_pass(9), CompositeSink({"only": sink}))
        assert sink.written == list(range(9)) and sink.finished is not None
        runs[type(sink).__name__] = (sink.finished, dict(pipe.counts), prior.encodes, pipe)
    (full, c_full, e_full, p_full), (lean, c_lean, e_lean, p_lean) = runs.values()
    assert c_full["prior_runs"] == e_full >= 1 and c_full["prior_skipped"] == 0
    assert c_lean["prior_runs"] == e_lean == 1  # the final run only
    # every run due has its seed index, run or skipped: the final one's is the same
    assert c_lean["prior_runs"] + c_lean["prior_skipped"] == p_full.prior_state.runs
    assert c_lean["output_frames"] == 1 and c_full["output_frames"] == 1 + len(range(0, 9, every))
    assert full.grids is not None and lean.grids is not None and set(full.grids) == set(lean.grids)
    for k in full.grids:
        np.testing.assert_array_equal(full.grids[k], lean.grids[k])
    np.testing.assert_array_equal(full.completion_world, lean.completion_world)  # same seed
    assert p_full.prior_state.runs == p_lean.prior_state.runs
    assert p_full.prior_state.n_points == p_lean.prior_state.n_points


def test_a_skipped_run_nothing_grew_past_is_the_final_run_under_its_own_index():
    s = PriorSchedule.from_config(load_config(overrides=SMALL).prior, load_config().fusion)
    assert s.next_run(10, (None, 0, False), final=True) is None  # below min_points (50)
    assert s.next_run(60, (None, 0, False), final=False) == 0
    assert s.next_run(60, (60, 1, False), final=True) is None  # ran on time: nothing to do
    assert s.next_run(60, (60, 1, True), final=True) == 0  # skipped: now, as run 0
    assert s.next_run(61, (60, 1, True), final=True) == 1  # grew since: a run of its own
    assert s.next_run(61, (60, 1, False), final=False) is None  # not grown enough to re-run


def test_skip_unread_frames_off_computes_every_output_frame():
    pipe, prior = _pipe("output.every=3", "output.skip_unread_frames=false")
    sink = _FinalOnly()
    pipe.run(side_pass(7), sink)
    assert pipe.counts["output_frames"] == 4 and pipe.counts["prior_skipped"] == 0


def test_interrupted_run_aborts_the_sinks():
    pipe, _ = _pipe()
    rec = _Recorder(fail_at=2)
    with pytest.raises(KeyboardInterrupt):
        pipe.run(side_pass(5), rec)
    assert rec.aborted and rec.finished is None


def test_empty_log_is_an_input_error():
    pipe, _ = _pipe()
    with pytest.raises(InputError, match="no frames"):
        pipe.run([], NullSink())


def test_frame_with_no_points_in_range_is_fine():
    pipe, _ = _pipe()
    f = side_pass(1)[0]
    r = pipe.step(Frame(f.stamp_ns, f.T_world_sensor, np.zeros((0, 3))))
    assert r.points_world.shape == (0, 3) and r.grids is not None


def test_final_result_reuses_the_grids_when_nothing_changed():
    # previews off: the run on the last frame is full, so the final result takes its grids
    pipe, prior = _pipe("output.every=1", "prior.regrow_fraction=0.25", "prior.preview=false")
    for f in side_pass(4):
        last = pipe.step(f)
    grids_before = prior.grids
    final = pipe.finish()
    assert not final.prior_ran and prior.grids == grids_before  # prior ran on frame 3 already
    assert final.grids is last.grids and final.mesh is last.mesh


def test_coarse_prior_grid_is_interpolated_exactly_for_linear_fields():
    from hfrecon.types import GridSpec
    from hfrecon.workspace import coarse_spec, upsample

    fine = GridSpec(np.array([1.0, 2.0, 3.0]), 0.1, (11, 7, 1))
    coarse = coarse_spec(fine, 0.4)
    assert coarse.shape == (4, 3, 1) and coarse.resolution == 0.4
    assert np.all(coarse.upper >= fine.upper - 0.4)
    field = np.array([1.0, 2.0, 3.0])
    up = upsample((coarse.centres() @ field).reshape(coarse.shape), coarse, fine)
    np.testing.assert_allclose(up, (fine.centres() @ field).reshape(fine.shape), atol=1e-5)
    assert coarse_spec(fine, 0.05).resolution == 0.1  # never finer than the grid


def test_prior_is_evaluated_on_the_coarse_grid(monkeypatch):
    pipe, prior = _pipe("fusion.prior_resolution=0.6", "output.every=1", "prior.preview=false")
    shapes = []
    orig = prior.occupancy_grid
    monkeypatch.setattr(
        prior, "occupancy_grid", lambda z, spec, tg: shapes.append(spec.shape) or orig(z, spec, tg)
    )
    r = pipe.step(side_pass(1)[0])
    tspec = pipe.workspace.target_spec()
    assert r.prior_ran and shapes == [
        tuple(int(np.ceil((n - 1) / 3 - 1e-9)) + 1 for n in tspec.shape)
    ]
    assert pipe.prior_state is not None and pipe.prior_state.grid.shape == tspec.shape


def test_only_listed_experts_are_built_and_computed():
    calls = []

    def fake_mirror(hilbert_map, spec, target, normal, offset):
        calls.append(spec.shape)
        return np.full(spec.shape, 0.5, np.float32)

    cfg = load_config(overrides=SMALL)  # experts: hilbert, prior
    pipe = ReconPipeline.from_config(
        cfg, hilbert=FakeHilbert(), prior=FakePrior(), mirror=fake_mirror
    )
    r = pipe.step(side_pass(1)[0])
    assert r.grids is not None
    assert pipe.mirror is None and calls == [] and "mirror" not in r.grids
    cfg = load_config(overrides=SMALL + ['fusion.experts=["hilbert", "mirror"]'])
    pipe = ReconPipeline.from_config(
        cfg, hilbert=FakeHilbert(), prior=FakePrior(), mirror=fake_mirror
    )
    assert pipe.prior is None
    for f in side_pass(4):
        pipe.step(f)
    assert pipe.finish().prior_ran is False and pipe.counts["prior_runs"] == 0
    assert calls  # the listed mirror ran


def test_grids_over_the_memory_budget_are_refused_before_anything_is_built():
    cfg = load_config(overrides=SMALL + ["workspace.resolution=0.001"])
    built = []

    class Watched(FakeHilbert):
        def __init__(self):
            built.append(1)
            super().__init__()

    with pytest.raises(ConfigError, match=r"the grids need ~.* GB .*max_memory_gb = 4:"):
        ReconPipeline.from_config(cfg, prior=FakePrior())
    assert built == []
    ok = load_config(
        overrides=SMALL + ["workspace.resolution=0.001", "workspace.max_memory_gb=1e4"]
    )
    ReconPipeline.from_config(ok, hilbert=Watched(), prior=FakePrior())  # raised: it builds
    assert built == [1]


def test_a_config_without_a_target_box_is_refused():
    with pytest.raises(ConfigError, match="no target box"):
        ReconPipeline.from_config(load_config(), hilbert=FakeHilbert(), prior=FakePrior())
