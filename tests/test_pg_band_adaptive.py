"""P_g from the hierarchy of lattices in a band only (issue 18, hfrecon/prior/pg_band.py)."""

from typing import Any

import numpy as np
import pytest
from prior_fakes import DATA, TIGHT, save_small_prior
from test_pg_adaptive import OPTS, SHAPE, _cells, _sigmoid, _slope

from hfrecon.config import PriorConfig
from hfrecon.geometry import TargetFrame
from hfrecon.prior import ShapePrior, pg_adaptive, pg_band
from hfrecon.prior.shape_prior import settings
from hfrecon.types import GridSpec


def _field(ijk):
    """A wide anisotropic Gaussian log-density plus a narrow bump (sigma 2 cells) at a band
    cell: the lattice alone misses it."""
    c = np.asarray(ijk, np.float64)
    x = c - np.array([20.0, 15.0, 9.0])
    lp = 2.0 - 0.5 * ((x[:, 0] / 9.0) ** 2 + (x[:, 1] / 7.0) ** 2 + (x[:, 2] / 3.5) ** 2)
    y = c - np.array([10.0, 10.0, 6.0])
    return lp + 3.0 * np.exp(-0.5 * (y**2).sum(axis=1) / 2.0**2)


def _shell(shape, centre, radii, width=1.0):
    """(shape) bool: the cells within `width` (in radii-normalised units x min radius) of an
    ellipsoid's surface: a band around a closed surface."""
    c = (_cells(shape) - np.asarray(centre)) / np.asarray(radii)
    r = np.sqrt((c**2).sum(axis=1))
    return (np.abs(r - 1.0) * min(radii) <= width).reshape(shape)


def test_weights_at_reproduce_cubics_on_uneven_nodes():
    pos = np.array([0.0, 2.0, 4.0, 6.0, 7.0])
    t = np.linspace(0.0, 7.0, 29)
    w = pg_band.weights_at(t, pos)
    for f in (lambda u: 1.0 + 0 * u, lambda u: u, lambda u: u**3 - 2 * u):
        np.testing.assert_allclose(w @ f(pos), f(t), atol=1e-9)
    np.testing.assert_allclose(pg_band.weights_at(pos, pos), np.eye(len(pos)), atol=1e-12)


def test_band_cells_within_0_01_from_fewer_evaluations():
    """A band around an ellipsoid through the bump: every band cell within 0.01 of the dense
    grid, from fewer evaluations than the whole box's scheme; every point the band mode
    evaluates lies in (the closed hull of) a block that meets the band, or is a node of the
    every-2nd-node lattice that fills the rest."""
    band = _shell(SHAPE, (20.0, 15.0, 9.0), (11.0, 7.0, 3.5))
    assert band[10, 10, 6] or band[10:12, 9:12, 5:8].any()
    dense = _sigmoid(_field(_cells(SHAPE))).reshape(SHAPE)
    seen = []

    def evaluate(ijk):
        seen.append(np.asarray(ijk).copy())
        return _field(ijk)

    kw: dict[str, Any] = dict(stride=(6, 6, 2), tol=0.003, **OPTS)
    box, s_box = pg_adaptive.refine(_field, _sigmoid, _slope, SHAPE, **kw)
    p, stats = pg_adaptive.refine(evaluate, _sigmoid, _slope, SHAPE, band=band, **kw)
    assert np.abs(p - dense)[band].max() <= 0.01
    assert stats["evaluated"] < s_box["evaluated"]
    assert stats["band_blocks"] < s_box["band_blocks"]
    pts = np.concatenate(seen)
    assert len(np.unique(pts, axis=0)) == len(pts) == stats["evaluated"]  # each point once
    st = np.array([6, 6, 2])
    inb = pg_adaptive._block_max(band.astype(np.float64), (6, 6, 2)) > 0
    in_hull = np.zeros(len(pts), bool)  # in the closed hull of a block that meets the band
    for d in np.ndindex(2, 2, 2):
        b = (pts - np.asarray(d)) // st
        ok = np.all((b >= 0) & (b < np.asarray(inb.shape)), axis=1)
        ok &= np.all((b * st <= pts) & (pts <= (b + 1) * st), axis=1)
        in_hull[ok] |= inb[tuple(b[ok].T)]
    m = (np.asarray(SHAPE) - 1) // st + 2
    idx = pts // st
    fill = np.all(pts % st == 0, axis=1) & np.all((idx % 2 == 0) | (idx == m - 1), axis=1)
    assert np.all(in_hull | fill) and in_hull.sum() < len(pts)
    loose_kw: dict[str, Any] = kw | dict(tol=9.0)
    loose, _ = pg_adaptive.refine(_field, _sigmoid, _slope, SHAPE, band=band, **loose_kw)
    assert np.abs(loose - dense)[band].max() > 0.05  # the refinement is what brings it in


def test_no_band_is_the_box_scheme():
    """`band` None: the whole box's scheme, and a band of every cell gives the same grid."""
    kw: dict[str, Any] = dict(stride=(6, 6, 2), tol=0.003, **OPTS)
    a, sa = pg_adaptive.refine(_field, _sigmoid, _slope, SHAPE, **kw)
    b, sb = pg_adaptive.refine(_field, _sigmoid, _slope, SHAPE, band=None, **kw)
    np.testing.assert_array_equal(a, b)
    assert sa == sb
    c, sc = pg_adaptive.refine(_field, _sigmoid, _slope, SHAPE, band=np.ones(SHAPE, bool), **kw)
    np.testing.assert_array_equal(a, c)
    assert sc["evaluated"] == sa["evaluated"] and sc["refined_blocks"] == sa["refined_blocks"]


@pytest.mark.usefixtures("torch_one_thread")
def test_flow_in_a_band_against_dense_grid(tmp_path):
    """The flow (pf_small, float64, fixed steps): every band cell within 0.01 of the dense
    grid, from fewer evaluations than the box's scheme; the same grid at another chunk."""
    path = save_small_prior(tmp_path)
    cfg = settings(PriorConfig()) | TIGHT | dict(occupancy_solver="rk4:6")
    prior = ShapePrior.load(path, dtype="float64", **cfg)
    latent = np.load(DATA / "pf_small_fixture.npz")["enc_mean"][0]
    target = TargetFrame.from_pose((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (10.0, 8.0, 4.0))
    n, half = 28, 3.0
    h = 2 * half / n
    spec = GridSpec(origin=np.full(3, -half + h / 2), resolution=h, shape=(n, n, n))
    dense = prior.occupancy_grid(latent, spec, target, dense=True).astype(np.float64)
    band = _shell(spec.shape, (13.5, 13.5, 13.5), (9.0, 7.0, 5.0))
    kw: dict[str, Any] = dict(
        stride=3, tol=0.002, screen=0.002, spread=3.0, order=2.5, axes=0.2, fine_tol=0.002
    )
    box = prior.occupancy_adaptive(latent, spec, target, **kw)
    n_box = prior.last_grid_stats["evaluated"]
    p = prior.occupancy_adaptive(latent, spec, target, band=band, **kw)
    assert np.abs(p - dense)[band].max() <= 0.01
    assert prior.last_grid_stats["evaluated"] < n_box
    assert np.abs(box - dense).max() <= 0.01
    prior.chunk = 97
    again = prior.occupancy_adaptive(latent, spec, target, band=band, **kw)
    np.testing.assert_allclose(again, p, atol=1e-6)
