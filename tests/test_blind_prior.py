"""The blind-cell prior wired into the pipeline (`prior.blind_prior`, hfrecon/fusion_blind.py):
P_g at cell resolution, the pipeline's own latent, only in the final result's blind cells."""

from __future__ import annotations

import numpy as np
import pytest
from pipeline_fakes import FakeHilbert, FakePrior, side_pass

from hfrecon.config import load_config
from hfrecon.errors import ConfigError
from hfrecon.fusion_blind import blind_cells
from hfrecon.pipeline import ReconPipeline
from hfrecon.prior.pg_grid import on_sublattice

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
    "prior.blind_prior=false",  # off unless a test turns it on (the default is on)
    "prior.blind_coarse_min=0.05",
    "prior.blind_samples=2000",
    "meshing.ridge=false",  # the written grid is the fused one itself: the lift is seen as is
]


class ShellPrior(FakePrior):
    """FakePrior with a flow's point query: P_g 0.97 on the unit sphere, a Gaussian of 0.15 m
    across it; counts the points it was asked about."""

    asked: int = 0

    def occupancy(self, latent, points_world, target) -> np.ndarray:
        self.asked += len(points_world)
        r = np.linalg.norm(np.asarray(points_world, float), axis=1)
        return 0.97 * np.exp(-0.5 * ((r - 1.0) / 0.15) ** 2)


def _unknown_mirror(hilbert_map, spec, target, normal, offset):
    return np.full(spec.shape, 0.5, np.float32)


def _run(*extra, weight: float | None = None):
    cfg = load_config(overrides=SETTINGS + list(extra) + ["output.every=1"])
    prior = ShellPrior()
    pipe = ReconPipeline.from_config(
        cfg, hilbert=FakeHilbert(), prior=prior, mirror=_unknown_mirror
    )
    if weight is not None:  # every run gated to `weight`, as the gate would
        run_prior = pipe._maybe_run_prior

        def gated(t, **kw):  # the run's job (pipeline: it may run on the output worker)
            job = run_prior(t, **kw)
            if job is None:
                return None

            def run() -> None:
                job()
                assert pipe.prior_state is not None
                pipe.prior_state.weight = weight

            return run

        pipe._maybe_run_prior = gated
    frames = [pipe.step(f) for f in side_pass(6)]
    return pipe, prior, frames, pipe.finish()


def test_lifts_only_the_final_results_blind_cells_on_the_prior_ridge():
    off_pipe, _, off_frames, off = _run()
    pipe, prior, frames, final = _run("prior.blind_prior=true")
    for a, b in zip(off_frames, frames, strict=True):  # intermediate frames: untouched
        if a.grids is not None:
            assert b.grids is not None
            np.testing.assert_array_equal(a.grids["fused"], b.grids["fused"])
    assert off.grids is not None and final.grids is not None and final.grid is not None
    mask = pipe.workspace.target_mask(final.grid)
    up = final.grids["fused"] > off.grids["fused"] + 1e-6
    assert up.sum() > 20
    assert np.all(blind_cells(final.grids, mask)[up])  # never a cell another expert reached
    r = np.linalg.norm(final.grid.centres(), axis=1).reshape(final.grid.shape)
    assert np.all(np.abs(r[up] - 1.0) <= 0.15)  # on the prior's surface
    c = pipe.counts
    assert c["blind_raised"] > 0 and c["blind_cells"] >= c["blind_raised"]
    assert prior.asked == c["blind_evaluated"] == c["blind_cells"]  # only there, stride 1
    assert final.mesh is not off.mesh and "prior_blind" in pipe.timings_s
    assert "blind_raised" not in off_pipe.counts


def test_stride_evaluates_fewer_points_and_gate_weight_zero_changes_nothing():
    pipe, prior, _, _ = _run("prior.blind_prior=true", "prior.blind_stride=2")
    assert 0 < prior.asked == pipe.counts["blind_evaluated"] < pipe.counts["blind_cells"]
    _, _, _, off = _run(weight=0.0)
    pipe0, prior0, _, gated = _run("prior.blind_prior=true", weight=0.0)
    assert prior0.asked == 0 and "blind_raised" not in pipe0.counts
    assert off.grids is not None and gated.grids is not None
    np.testing.assert_array_equal(off.grids["fused"], gated.grids["fused"])


def test_on_sublattice_is_exact_on_its_nodes_and_for_linear_fields():
    rng = np.random.default_rng(0)
    where = rng.random((9, 8, 7)) < 0.3
    origin = np.array([1.0, -2.0, 0.5])

    def f(x):
        return 2 * x[:, 0] - x[:, 1] + 0.5 * x[:, 2] + 1

    exact = f(origin + np.argwhere(where) * 0.1)
    v1, n1 = on_sublattice(f, where, origin, 0.1, 1)
    v2, n2 = on_sublattice(f, where, origin, 0.1, 2)
    np.testing.assert_array_equal(v1, exact)
    np.testing.assert_allclose(v2, exact, atol=1e-12)
    assert n1 == where.sum()
    sq = on_sublattice(lambda x: (x**2).sum(1), where, origin, 0.1, 2)[0]
    ijk = np.argwhere(where)
    on = np.all(ijk % 2 == 0, axis=1)
    np.testing.assert_allclose(sq[on], (((origin + ijk * 0.1) ** 2).sum(1))[on], atol=1e-12)


def test_bad_settings_are_config_errors():
    for bad in ("prior.blind_stride=0", "prior.blind_floor=1.0", "prior.blind_min_p=0.4"):
        with pytest.raises(ConfigError):
            load_config(overrides=[bad])


def test_a_final_result_from_the_last_output_frames_grids_is_lifted_and_remeshed():
    cfg = load_config(
        overrides=SETTINGS
        + ["output.every=1", "prior.regrow_fraction=0.25", "prior.blind_prior=true"]
        + ["prior.preview=false"]  # the last run is full: the final result takes its grids
    )
    pipe = ReconPipeline.from_config(
        cfg, hilbert=FakeHilbert(), prior=ShellPrior(), mirror=_unknown_mirror
    )
    for f in side_pass(4):
        last = pipe.step(f)
    final = pipe.finish()
    assert not final.prior_ran and last.grids is not None and final.grids is not None
    assert final.grid is not None and pipe.counts["blind_raised"] > 0
    up = final.grids["fused"] > last.grids["fused"] + 1e-6
    assert up.any() and final.mesh is not last.mesh
    assert np.all(blind_cells(final.grids, pipe.workspace.target_mask(final.grid))[up])
    np.testing.assert_array_equal(final.grids["hilbert"], last.grids["hilbert"])


@pytest.mark.parametrize("width", [0.0, 0.1, 0.25])
def test_band_index_is_focus_bands_cells(width):
    from hfrecon.prior.pg_grid import band_index, focus_band

    rng = np.random.default_rng(1)
    shape, origin = (23, 17, 11), np.array([-1.0, 2.0, 0.5])
    pts = origin + rng.uniform(-0.3, 2.6, (200, 3))  # some outside the grid
    got = band_index(pts, origin, 0.1, shape, width)
    np.testing.assert_array_equal(got, np.flatnonzero(focus_band(pts, origin, 0.1, shape, width)))
    assert len(band_index(np.zeros((0, 3)), origin, 0.1, shape, width)) == 0


def test_band_cells_reads_the_blind_coarse_high_cells_of_the_band():
    from hfrecon.fusion_blind import BlindPrior, band_cells
    from hfrecon.prior.pg_grid import focus_band
    from hfrecon.types import GridSpec

    rng = np.random.default_rng(2)
    spec = GridSpec(np.array([-1.5, -1.5, -1.5]), 0.1, (31, 31, 31))
    grids = {
        "hilbert": np.where(rng.random(spec.shape) < 0.3, 0.7, 0.5).astype(np.float32),
        "mirror": np.where(rng.random(spec.shape) < 0.3, 0.6, 0.5).astype(np.float32),
        "prior": rng.random(spec.shape).astype(np.float32),
    }
    mask = np.zeros(spec.shape, bool)
    mask[3:-3, 3:-3, 3:-3] = True
    blind = BlindPrior(samples=300, band=0.1, coarse_min=0.3, floor=0.3, min_p=0.9, ridge_sigma=2)
    prior = ShellPrior()

    class State:
        latent = np.zeros(4)
        completion_world = np.zeros((0, 3))

    pg, cell, stats = band_cells(
        prior, State(), grids, mask, spec, None, blind, seed=5, temperature=1.0
    )
    near = prior.sample(None, 300, None, seed=5)
    want = blind_cells(grids, mask) & (grids["prior"] >= 0.3)
    want &= focus_band(near, spec.origin, spec.resolution, spec.shape, 0.1)
    np.testing.assert_array_equal(cell, want)
    assert stats["blind_cells"] == prior.asked == want.sum() > 0
    np.testing.assert_array_equal(pg[~cell], grids["prior"][~cell])
    np.testing.assert_allclose(pg[cell], prior.occupancy(None, spec.centres()[cell.ravel()], None))
