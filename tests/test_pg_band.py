"""P_g band mode without growth (issue 18): exact in the band, the coarse grid elsewhere."""

import numpy as np
import pytest
from prior_fakes import DATA, TIGHT, save_small_prior

from hfrecon.config import PriorConfig
from hfrecon.geometry import TargetFrame
from hfrecon.prior import ShapePrior, pg_grid
from hfrecon.prior.shape_prior import settings
from hfrecon.types import GridSpec
from hfrecon.workspace import coarse_spec, upsample

TARGET = TargetFrame.from_pose((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (10.0, 8.0, 4.0))

pytestmark = pytest.mark.usefixtures("torch_one_thread")


@pytest.fixture(scope="module")
def prior(tmp_path_factory):
    path = save_small_prior(tmp_path_factory.mktemp("prior"))
    tight = TIGHT | dict(chunk=4096)
    return ShapePrior.load(path, dtype="float64", **(settings(PriorConfig()) | tight))


@pytest.fixture(scope="module")
def latent():
    return np.load(DATA / "pf_small_fixture.npz")["enc_mean"][0]


def _cube(half: float, n: int) -> GridSpec:
    h = 2 * half / n
    return GridSpec(origin=np.full(3, -half + h / 2), resolution=h, shape=(n, n, n))


def test_refine_without_growth_evaluates_exactly_the_band():
    """grow=False: every focus cell that is not quiet holds the exact value, every other cell
    the interpolation, and nothing else is evaluated (no probes, no rim)."""
    fine = _cube(2.0, 24)
    cspec = coarse_spec(fine, 4 * fine.resolution)

    def f(points):
        return 1.0 / (1.0 + np.exp((np.linalg.norm(points, axis=1) - 1.0) / 0.1))

    coarse = f(cspec.centres()).reshape(cspec.shape)
    interpolated = upsample(coarse, cspec, fine).astype(np.float64)
    exact = f(fine.centres()).reshape(fine.shape)
    cell_of = pg_grid.coarse_cell_index(fine.shape, fine.resolution, cspec.resolution)
    shell = np.abs(np.linalg.norm(fine.centres(), axis=1) - 1.0).reshape(fine.shape) < 0.2
    far = np.zeros(fine.shape, bool)
    far[:2, :2, :2] = True  # a measured corner where every coarse value is ~0: evaluated too
    calls = []

    def evaluate(idx):
        calls.append(len(idx))
        return exact.flat[idx]

    band = shell | far
    p, stats = pg_grid.refine(evaluate, interpolated, coarse, cell_of, band, tol=0.005, grow=False)
    assert coarse[0, 0, 0] < 1e-4
    assert band.sum() > 0 and stats["evaluated"] == band.sum() == sum(calls)
    assert stats["probed"] == 0 and len(calls) == 1
    np.testing.assert_array_equal(p[band], exact[band])
    np.testing.assert_array_equal(p[~band], interpolated[~band])
    assert np.abs(p - exact)[band].max() == 0.0
    assert np.abs(interpolated - exact)[shell].max() > 0.01  # the band was worth evaluating


def test_band_error_bound_against_dense(prior, latent):
    """The flow, small case: inside the band within 0.01 of the dense grid; the band holds the
    dense grid's P >= 0.5 cells (the prior's samples mark its high-density region); cheaper."""
    spec = _cube(3.0, 24)
    dense = prior.occupancy_grid(latent, spec, TARGET, dense=True).astype(np.float64)
    samples = prior.sample(latent, 512, TARGET, temperature=0.8)
    width = 1.5 * spec.resolution
    band = prior.occupancy_band(
        latent,
        spec,
        TARGET,
        samples,
        coarse_resolution=4 * spec.resolution,
        band=width,
        grow=False,
    ).astype(np.float64)
    stats = dict(prior.last_grid_stats)
    inside = pg_grid.focus_band(samples, spec.origin, spec.resolution, spec.shape, width)
    assert np.abs(band - dense)[inside].max() <= 0.01
    occupied = dense >= 0.5
    assert occupied.sum() > 0
    assert (occupied & ~inside).sum() <= 0.02 * occupied.sum()
    assert stats["evaluated"] <= 0.6 * stats["cells"]
    cspec = coarse_spec(spec, 4 * spec.resolution)
    coarse = upsample(prior.occupancy_grid(latent, cspec, TARGET), cspec, spec)
    assert np.abs(coarse - dense)[inside].max() > 0.05  # the coarse grid alone is far off there
