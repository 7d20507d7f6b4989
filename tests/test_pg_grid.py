"""P_g at cell resolution where it matters (hfrecon.prior.pg_grid, issue 18), on analytic fields
whose exact value is known everywhere."""

from typing import cast

import numpy as np
import pytest

from hfrecon.prior import pg_grid
from hfrecon.types import GridSpec
from hfrecon.workspace import coarse_spec, upsample


def _shell(points):
    """A smooth 'shape': P = 1 inside an ellipsoid, falling to 0 over ~0.3 m outside it."""
    r = np.sqrt(((points / np.array([2.0, 1.0, 0.5])) ** 2).sum(axis=1))
    return 1.0 / (1.0 + np.exp((r - 1.0) / 0.08))


def _setup(step=5):
    spec = GridSpec(np.array([-3.0, -2.0, -1.2]), 0.1, (61, 41, 25))
    cspec = coarse_spec(spec, step * spec.resolution)
    coarse = _shell(cspec.centres()).reshape(cspec.shape)
    interp = upsample(coarse, cspec, spec).astype(np.float64)
    cell_of = pg_grid.coarse_cell_index(spec.shape, spec.resolution, cspec.resolution)
    return spec, cspec, coarse, interp, cell_of


def test_corner_stats_are_over_the_eight_corners():
    c = np.arange(24, dtype=float).reshape(2, 3, 4)
    spread, top = pg_grid.corner_stats(c)
    assert spread.shape == (1, 2, 3)
    # corners of cell (0, 1, 2): c[0:2, 1:3, 2:4]
    assert top[0, 1, 2] == c[0:2, 1:3, 2:4].max()
    assert spread[0, 1, 2] == c[0:2, 1:3, 2:4].max() - c[0:2, 1:3, 2:4].min()


def test_coarse_cells_hold_their_fine_centres():
    cell = pg_grid.coarse_cell_index((11,), 0.1, 0.5)[0]
    np.testing.assert_array_equal(cell, [0, 0, 0, 0, 0, 1, 1, 1, 1, 1, 2])


def test_refine_is_within_tol_of_the_dense_field_and_evaluates_a_fraction():
    spec, cspec, coarse, interp, cell_of = _setup()
    centres = spec.centres()
    exact = _shell(centres).reshape(spec.shape)
    calls = []

    def evaluate(idx):
        calls.append(len(idx))
        return _shell(centres[idx])

    focus = np.zeros(spec.shape, bool)
    p, stats = pg_grid.refine(evaluate, interp, coarse, cell_of, focus, tol=0.005)
    assert np.abs(p - exact).max() <= 0.01
    assert np.abs(interp - exact).max() > 0.05  # the coarse grid alone is not enough
    assert stats["evaluated"] == sum(calls) < 0.5 * exact.size


def test_focus_cells_are_exact_and_quiet_ones_skipped():
    spec, cspec, coarse, interp, cell_of = _setup()
    centres = spec.centres()
    near = np.array([[1.9, 0.0, 0.0]])  # on the ellipsoid's tip
    far = np.array([[-2.9, -1.9, -1.1]])  # where every coarse corner is ~0
    focus = pg_grid.focus_band(np.vstack([near, far]), spec.origin, 0.1, spec.shape, 0.3)
    assert focus.sum() > 123  # one whole ball of radius 3 cells, one cut by the grid's corner
    seen = np.zeros(int(np.prod(spec.shape)), bool)

    def evaluate(idx):
        seen[idx] = True
        return _shell(centres[idx])

    pg_grid.refine(evaluate, interp, coarse, cell_of, focus, tol=0.005)
    seen = seen.reshape(spec.shape)
    near_band = pg_grid.focus_band(near, spec.origin, 0.1, spec.shape, 0.3)
    far_band = pg_grid.focus_band(far, spec.origin, 0.1, spec.shape, 0.3)
    assert seen[near_band].all()
    assert not seen[far_band].any()


@pytest.mark.parametrize("width, cells", [(0.0, 1), (0.1, 7), (0.2, 33)])
def test_focus_band_is_a_ball_of_cells(width, cells):
    mask = pg_grid.focus_band(np.array([[0.5, 0.5, 0.5]]), np.zeros(3), 0.1, (11, 11, 11), width)
    assert mask.sum() == cells and mask[5, 5, 5]


def test_prior_grid_takes_the_band_only_when_asked_and_only_for_a_shape_prior():
    from hfrecon.config import FusionConfig, PriorConfig
    from hfrecon.geometry import TargetFrame
    from hfrecon.pipeline_parts import PriorSchedule, prior_grid
    from hfrecon.prior.shape_prior import ShapePrior
    from hfrecon.types import ShapePriorModel
    from hfrecon.workspace import Workspace

    target = TargetFrame.from_pose((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (2.0, 1.0, 1.0))
    ws = Workspace(target=target, resolution=0.1, margin=0.2, scene_padding=0.2)
    seen = np.array([[0.5, -0.3, 0.0]])

    class Coarse:
        def occupancy_grid(self, latent, spec, target):
            return np.full(spec.shape, 0.25, np.float32)

    class Band(ShapePrior):
        def __init__(self):  # no weights: only the call is checked
            self.calls = []

        def occupancy_band(self, latent, spec, target, focus, *, coarse_resolution, band):
            self.calls.append((spec.shape, focus.copy(), coarse_resolution, band))
            return np.ones(spec.shape, np.float32)

        def occupancy_grid(self, latent, spec, target, *, dense=False):
            self.calls.append("coarse")
            return np.zeros(spec.shape, np.float32)

    band = PriorSchedule.from_config(PriorConfig(grid_mode="band", band_width=0.2), FusionConfig())
    coarse = PriorSchedule.from_config(PriorConfig(), FusionConfig())
    z = np.zeros(3)
    fake = cast(ShapePriorModel, Coarse())
    g = prior_grid(fake, z, ws, band, lambda: seen)  # not a ShapePrior: the coarse grid
    assert g.shape == ws.target_shape() and np.allclose(g, 0.25)
    b = Band()
    assert np.all(prior_grid(b, z, ws, band, lambda: seen) == 1.0)
    assert len(b.calls) == 1
    shape, focus, res, width = b.calls[0]
    assert shape == ws.target_shape() and res == FusionConfig().prior_resolution and width == 0.2
    np.testing.assert_array_equal(focus, seen)
    assert np.all(prior_grid(b, z, ws, coarse, lambda: seen) == 0.0)  # the default: coarse
    assert b.calls[1:] == ["coarse"]
