"""The final result's tail made shorter with the same bits (issue 18, thirteenth pass): the
final prior run's blind-cell samples decoded on the gate's thread (`fusion_blind.ahead`), the
blind cells' flow in two halves (`fusion_blind.split_occupancy`), and the final result's
map grids reused from the last output frame when only the prior ran since
(`pipeline_overlap.retake`)."""

from __future__ import annotations

import threading
from typing import cast

import numpy as np
import pytest
from pipeline_fakes import FakeHilbert, FakePrior, side_pass

from hfrecon import fusion_blind, pipeline_overlap
from hfrecon.config import load_config
from hfrecon.pipeline import ReconPipeline

SETTINGS = [
    "target.center=[0, 0, 0]",
    "target.size=[2.0, 2.0, 2.0]",
    "workspace.resolution=0.1",
    "workspace.margin=0.2",
    "workspace.scene_padding=0.5",
    "prior.min_points=50",
    "meshing.min_component_faces=0",
    'fusion.experts=["hilbert", "prior", "mirror"]',
    "fusion.rule=poe_x_prior",
    "prior.blind_prior=true",
    "prior.blind_coarse_min=0.05",
    "prior.blind_samples=2000",
    "meshing.ridge=false",
    "output.every=1",
]


class ShellPrior(FakePrior):
    """P_g 0.97 on the unit sphere (a Gaussian of 0.15 m across it); records the threads its
    samples were decoded on and the sizes of its point queries."""

    def __init__(self) -> None:
        self.sampled: list[tuple[int, int]] = []  # (n, thread ident)
        self.queries: list[int] = []
        self.calibrated = 0

    def sample(self, latent, n, target, *, seed, temperature=1.0) -> np.ndarray:
        self.sampled.append((int(n), threading.get_ident()))
        return super().sample(latent, n, target, seed=seed, temperature=temperature)

    def occupancy(self, latent, points_world, target) -> np.ndarray:
        self.queries.append(len(points_world))
        r = np.linalg.norm(np.asarray(points_world, float), axis=1)
        return 0.97 * np.exp(-0.5 * ((r - 1.0) / 0.15) ** 2)

    def calibration(self, latent):
        self.calibrated += 1
        return None, None


def _unknown_mirror(hilbert_map, spec, target, normal, offset):
    return np.full(spec.shape, 0.5, np.float32)


def _run(threads: bool, frames: int = 6, *extra: str):
    cfg = load_config(overrides=[*SETTINGS, f"output.threads={str(threads).lower()}", *extra])
    prior = ShellPrior()
    pipe = ReconPipeline.from_config(
        cfg, hilbert=FakeHilbert(), prior=prior, mirror=_unknown_mirror
    )
    for f in side_pass(frames):
        pipe.step(f)
    return pipe, prior, pipe.finish()


def test_the_final_runs_blind_samples_are_decoded_on_the_gate_thread_with_the_same_bits():
    p0, prior0, inline = _run(False)
    p1, prior1, ahead = _run(True)
    assert inline.grids is not None and ahead.grids is not None
    for name, g in inline.grids.items():
        np.testing.assert_array_equal(g, ahead.grids[name])
    assert inline.mesh is not None and ahead.mesh is not None
    np.testing.assert_array_equal(inline.mesh.vertices, ahead.mesh.vertices)
    assert p0.counts == p1.counts and p1.counts["blind_raised"] > 0
    main = threading.get_ident()
    blind0 = [t for n, t in prior0.sampled if n == 2000]
    blind1 = [t for n, t in prior1.sampled if n == 2000]
    assert blind0 == [main]  # threads off: after the fusion, on the caller's thread
    assert len(blind1) == 1 and blind1[0] != main  # threads: once, beside the P_g grid
    assert p0._blind_ahead is None and p1._blind_ahead is not None
    state = p1.prior_state
    assert state is not None
    want = prior1.sample(state.latent, 2000, None, seed=p1.seed + state.runs - 1, temperature=0.8)
    np.testing.assert_array_equal(p1._blind_ahead[1].result(), want)


def test_a_gate_that_leaves_the_prior_out_decodes_no_blind_samples():
    # one prior run, on the frame: no final run (a preview would run again in full at the end)
    pipe, prior, _ = _run(True, 1, "prior.preview=false")
    assert pipe.counts["prior_runs"] == 1 and pipe._blind_ahead is None
    before = len(prior.sampled)

    class Out:
        weight = 0.0

    fusion_blind.ahead(pipe, prior, Out(), np.zeros(4), 0)
    assert pipe._blind_ahead is None and len(prior.sampled) == before
    Out.weight = 0.5
    fusion_blind.ahead(pipe, prior, Out(), np.zeros(4), 0)
    assert pipe._blind_ahead is not None
    pipe._blind_ahead[1].result()  # decoded on a thread of its own
    assert len(prior.sampled) == before + 1


@pytest.mark.parametrize("n", [0, 1023, 1024, 1500, 5000])
def test_split_occupancy_splits_at_a_block_in_either_mode(n):
    x = np.random.default_rng(n).normal(size=(n, 3))
    calls = []
    for threads in (False, True):
        prior = ShellPrior()
        got = fusion_blind.split_occupancy(prior, None, x, None, threads=threads)
        np.testing.assert_array_equal(got, prior.occupancy(None, x, None))
        calls.append(prior.queries[:-1])
    half = (n // 2) // fusion_blind.SPLIT * fusion_blind.SPLIT
    assert calls[0] == calls[1] == ([half, n - half] if half else [n])


def test_split_occupancy_has_the_flows_bits():
    """On this machine's BLAS a point's flow is the same bits in a call of any size split at a
    block boundary: the two halves equal one call (the real prior, its P_g solver)."""
    torch = pytest.importorskip("torch")
    from hfrecon.geometry import TargetFrame
    from hfrecon.prior import ShapePrior

    cfg = load_config(overrides=["prior.occupancy_solver=rk4:2"])
    prior = ShapePrior.from_config(cfg.prior)
    target = TargetFrame.from_pose([0, 0, 0], [0, 0, 0], [10.0, 8.0, 3.0])
    rng = np.random.default_rng(0)
    pts = target.to_world(rng.uniform(-0.5, 0.5, (600, 3)) * [10.0, 8.0, 3.0])
    before = torch.get_num_threads()
    try:
        torch.set_num_threads(1)
        latent = prior.encode(pts, target)
        x = target.to_world(rng.uniform(-0.5, 0.5, (1300, 3)) * [10.0, 8.0, 3.0])
        whole = prior.occupancy(latent, x, target)
        for threads in (False, True):
            got = fusion_blind.split_occupancy(prior, latent, x, target, threads=threads)
            np.testing.assert_array_equal(got, whole)
    finally:
        torch.set_num_threads(before)


def test_the_final_result_reuses_the_map_grids_taken_at_the_last_output_frame(monkeypatch):
    p0, _, final0 = _run(True)
    calls = []
    original = pipeline_overlap.take_grids

    def counted(pipe, spec, t):
        calls.append(pipe.counts["frames"])
        return original(pipe, spec, t)

    monkeypatch.setattr(pipeline_overlap, "take_grids", counted)
    p1, _, final1 = _run(True)
    assert p1.counts["prior_runs"] >= 2
    # every output frame took its grids; the final result (no frame since the last one, only
    # the final prior run) took none
    assert len(calls) == p1.counts["output_frames"] - 1
    import hfrecon.pipeline as pipeline_mod

    monkeypatch.setattr(pipeline_mod, "retake", counted)
    calls.clear()
    p2, _, final2 = _run(True)
    assert len(calls) == p2.counts["output_frames"]  # without the reuse: taken again
    assert final0.grids is not None and final2.grids is not None and final1.grids is not None
    for name, g in final2.grids.items():
        np.testing.assert_array_equal(g, final0.grids[name])
        np.testing.assert_array_equal(g, final1.grids[name])


@pytest.mark.parametrize("threads", [False, True])
def test_the_final_tie_order_is_made_beside_the_meshing_with_the_same_bits(threads):
    from hfrecon import fusion
    from hfrecon.pipeline_parts import Timer

    pipe, _, final = _run(threads, frames=4)
    assert final.grids is not None and final.grid is not None
    grids = dict(final.grids)
    t = Timer({})
    on = []
    original = fusion.order_ties

    def recorded(*a, **k):
        on.append(threading.get_ident())
        return original(*a, **k)

    fusion.order_ties = recorded
    try:
        mesh, ordered = pipeline_overlap.mesh_and_order(pipe, t, grids, final.grid, True)
        none = pipeline_overlap.mesh_and_order(pipe, t, grids, final.grid, False)[1]
    finally:
        fusion.order_ties = original
    mask = pipe.workspace.target_mask(final.grid)
    np.testing.assert_array_equal(ordered, original(pipe.rule, grids["fused"], grids, mask))
    np.testing.assert_array_equal(mesh.vertices, pipe.mesher(grids["fused"], final.grid).vertices)
    assert none is None and len(on) == 1
    assert (on[0] != threading.get_ident()) == threads  # beside the meshing with threads
    assert set(t.totals) == {"meshing", "fusion"}


def test_a_failed_encoding_reaches_the_gates_then_instead_of_leaving_it_waiting():
    from hfrecon.pipeline_parts import PriorSchedule, Timer, prior_parts

    class Broken(ShellPrior):
        def encode(self, points_world, target):
            raise RuntimeError("no latent")

    seen = []
    errors = []

    def call():
        try:
            prior_parts(
                Broken(), lambda prior, cloud, target, rng: "decided", Timer({}),
                cloud=np.zeros((3, 3)), points=np.zeros((3, 3)), target=None,
                grid=lambda latent: latent, schedule=cast(PriorSchedule, None), seed=0,
                rng=np.random.default_rng(0), threads=True,
                then=lambda decision, latent: seen.append((decision, latent)),
            )  # fmt: skip
        except RuntimeError as e:
            errors.append(str(e))

    th = threading.Thread(target=call, daemon=True)
    th.start()
    th.join(timeout=30)
    assert not th.is_alive() and errors == ["no latent"] and seen == []
