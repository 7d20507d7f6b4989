"""ShapePrior in the world frame: change of variables, sampling, occupancy, grids, loading."""

from typing import Any

import numpy as np
import pytest
import torch
from prior_fakes import CENTRE_MODEL, DATA, STD, TIGHT, save_small_prior

from hfrecon.config import PriorConfig
from hfrecon.errors import CheckpointError, InputError
from hfrecon.geometry import TargetFrame
from hfrecon.prior import ShapePrior
from hfrecon.prior import density as D
from hfrecon.prior.shape_prior import settings
from hfrecon.types import GridSpec

TARGET_A = TargetFrame.from_pose((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (10.0, 8.0, 4.0))
TARGET_B = TargetFrame.from_pose((3.0, -2.0, 5.0), (10.0, -5.0, 40.0), (20.0, 16.0, 8.0))


pytestmark = pytest.mark.usefixtures("torch_one_thread")


@pytest.fixture(scope="module")
def weights(tmp_path_factory):
    """pf_small's non-trivial weights, saved in the hfrecon format with a compact normalisation."""
    return save_small_prior(tmp_path_factory.mktemp("prior"))


def _settings(**changes) -> dict[str, Any]:
    """The config's ShapePrior settings with the tight tolerances these tests compare at."""
    return settings(PriorConfig()) | TIGHT | changes


@pytest.fixture(scope="module")
def prior(weights):
    return ShapePrior.load(
        weights, dtype="float64", **_settings(calibration_samples=512, chunk=4096)
    )


@pytest.fixture(scope="module")
def latent():
    return np.load(DATA / "pf_small_fixture.npz")["enc_mean"][0]


def _a_to_b(points_world_a):
    """The same physical configuration, moved, rotated and scaled x2 with target B."""
    return TARGET_B.to_world(2.0 * TARGET_A.to_target(points_world_a))


def _cube(half: float, n: int) -> GridSpec:
    h = 2 * half / n
    return GridSpec(origin=np.full(3, -half + h / 2), resolution=h, shape=(n, n, n))


def test_metric_log_density_change_of_variables(prior, latent):
    pts = np.random.default_rng(0).normal(0, 0.4, (50, 3))
    la = prior.log_density(latent, pts, TARGET_A)
    lb = prior.log_density(latent, _a_to_b(pts), TARGET_B)
    np.testing.assert_allclose(lb, la - 3 * np.log(2.0), atol=1e-6)
    x_model = (pts / 10.0 + STD * CENTRE_MODEL) / STD
    lm = D.log_density(prior.model, latent, x_model, atol=1e-5, rtol=1e-5).numpy()
    np.testing.assert_allclose(la, lm - 3 * np.log(10.0 * STD), atol=1e-6)


def test_metric_density_integrates_to_one(prior, latent):
    for target, half in ((TARGET_A, 1.8), (None, 3.6)):
        spec = _cube(half, 18)
        c = spec.centres()
        if target is None:  # target B is rotated: integrate over B's own target frame box
            target, c = TARGET_B, TARGET_B.to_world(c)
        mass = np.exp(prior.log_density(latent, c, target)).sum() * spec.resolution**3
        assert mass == pytest.approx(1.0, abs=0.03), mass


def test_samples_land_in_the_target_box(prior, latent):
    for target in (TARGET_A, TARGET_B):
        s = prior.sample(latent, 400, target, seed=3)
        assert s.shape == (400, 3) and target.inside(s).mean() == 1.0
    s_a = prior.sample(latent, 50, TARGET_A, seed=3)
    np.testing.assert_allclose(_a_to_b(s_a), prior.sample(latent, 50, TARGET_B, seed=3), atol=1e-9)
    assert not np.allclose(s_a, prior.sample(latent, 50, TARGET_A, seed=4))
    near = prior.sample(latent, 400, TARGET_A, seed=3, temperature=0.5)
    assert np.linalg.norm(near, axis=1).mean() < np.linalg.norm(s_a, axis=1).mean() * 0.9


def test_occupancy_is_calibrated_and_monotone(prior, latent):
    cal, xs = prior.calibration(latent)
    world = prior.to_world(xs, TARGET_A)
    p = prior.occupancy(latent, world, TARGET_A)
    assert np.mean(p >= 0.5) == pytest.approx(0.9, abs=0.02)  # the mass the P_g >= 0.5 set holds
    lp = prior.log_density(latent, world, TARGET_A) + prior.log_scale(TARGET_A)  # model units
    tight = cal(lp)  # the map itself is strictly increasing (test_prior_density)
    assert np.abs(p - tight).max() < 0.01  # P_g at its looser solver tolerance
    far = prior.occupancy(latent, np.array([[4.0, 3.0, 1.5]]), TARGET_A)
    assert far[0] < 1e-3


def test_occupancy_grid_independent_of_resolution(prior, latent):
    coarse = _cube(1.6, 8)
    h = coarse.resolution / 3  # fine centres j = 3 i + 1 are exactly the coarse centres
    fine = GridSpec(origin=coarse.origin - h, resolution=h, shape=(24, 24, 24))
    np.testing.assert_allclose(
        fine.centres().reshape(24, 24, 24, 3)[1::3, 1::3, 1::3],
        coarse.centres().reshape(8, 8, 8, 3),
        atol=1e-12,
    )
    g_c = prior.occupancy_grid(latent, coarse, TARGET_A)
    g_f = prior.occupancy_grid(latent, fine, TARGET_A)
    assert g_c.shape == (8, 8, 8) and g_c.dtype == np.float32
    np.testing.assert_allclose(g_f[1::3, 1::3, 1::3], g_c, atol=2e-3)
    assert g_c.max() > 0.9 and g_c.min() < 0.01
    direct = prior.occupancy(latent, coarse.centres()[:100], TARGET_A)  # fewer queries, same P_g
    np.testing.assert_allclose(direct, g_c.reshape(-1)[:100], atol=2e-3)


def test_sparse_grid_matches_dense(prior, latent):
    spec = _cube(3.0, 20)
    sparse = prior.occupancy_grid(latent, spec, TARGET_A)
    stats = dict(prior.last_grid_stats)
    dense = prior.occupancy_grid(latent, spec, TARGET_A, dense=True)
    assert np.abs(sparse - dense).max() <= 0.01
    assert stats["evaluated"] < 0.6 * stats["cells"]  # it did skip the empty part of the box


def test_encode_is_frame_invariant(prior):
    pts = np.random.default_rng(1).normal(0, 0.4, (300, 3))
    za = prior.encode(pts, TARGET_A)
    assert za.shape == (16,) and za.dtype == np.float64
    np.testing.assert_allclose(prior.encode(_a_to_b(pts), TARGET_B), za, atol=1e-9)
    for bad in (np.zeros((0, 3)), np.full((5, 3), np.nan), np.zeros((5, 2))):
        with pytest.raises(InputError):
            prior.encode(bad, TARGET_A)
    with pytest.raises(InputError, match="latent"):
        prior.log_density(np.zeros(3), pts, TARGET_A)


def test_from_config_float32(weights, latent):
    cfg = PriorConfig(weights=str(weights), calibration_samples=256, atol=1e-5, rtol=1e-5)
    prior = ShapePrior.from_config(cfg)
    assert next(prior.model.parameters()).dtype == torch.float32
    pts = np.random.default_rng(0).normal(0, 0.4, (20, 3))
    ref = ShapePrior.load(weights, dtype="float64", **_settings(calibration_samples=2048))
    ref = ref.log_density(latent, pts, TARGET_A)
    np.testing.assert_allclose(prior.log_density(latent, pts, TARGET_A), ref, atol=2e-3)
    assert prior.card["name"] == "pf_small"


def test_missing_weights_are_a_clear_error(tmp_path):
    with pytest.raises(CheckpointError, match="no such weights file"):
        ShapePrior.load(tmp_path / "nope.pt", dtype="float32", **_settings())


def test_threads_are_restored(weights, latent):
    prior = ShapePrior.load(
        weights, dtype="float64", **_settings(calibration_samples=64, threads=1)
    )
    torch.set_num_threads(2)
    try:
        prior.log_density(latent, np.zeros((4, 3)), TARGET_A)
        assert torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(1)


def test_band_grid_matches_dense(prior, latent):
    """grid_mode 'band' (issue 18): coarse P_g refined where it bends and near the seen surface."""
    spec = _cube(3.0, 24)
    dense = prior.occupancy_grid(latent, spec, TARGET_A, dense=True)
    _, xs = prior.calibration(latent)
    seen = prior.to_world(xs[:100], TARGET_A)
    band = prior.occupancy_band(
        latent, spec, TARGET_A, seen, coarse_resolution=3 * spec.resolution, band=0.3
    )
    stats = dict(prior.last_grid_stats)
    assert band.shape == spec.shape and band.dtype == np.float32
    assert np.abs(band - dense).max() <= 0.01
    assert stats["evaluated"] < 0.6 * stats["cells"] and stats["focus"] > 0
    coarse_only = prior.occupancy_band(
        latent, spec, TARGET_A, seen, coarse_resolution=spec.resolution, band=0.3
    )  # no coarser lattice: the sparse grid itself
    np.testing.assert_array_equal(coarse_only, prior.occupancy_grid(latent, spec, TARGET_A))
