"""P_g from a hierarchy of lattices, tricubic, refined where the probes say (issue 18)."""

from typing import Any

import numpy as np
import pytest
from prior_fakes import DATA, TIGHT, save_small_prior

from hfrecon.config import PriorConfig
from hfrecon.geometry import TargetFrame
from hfrecon.prior import ShapePrior, pg_adaptive
from hfrecon.prior.shape_prior import settings
from hfrecon.types import GridSpec

SHAPE = (41, 30, 19)
# a low screen (the fields here are small) and order 2 (bumps of 2 cells: the prior's finest
# parts are wider; the shipped 2.5 is chosen on the dives' dense grids, issue-18-pg-14.md)
OPTS: dict[str, Any] = dict(screen=0.0005, spread=3.0, order=2.0)


def _cells(shape):
    return np.stack(np.meshgrid(*[np.arange(n) for n in shape], indexing="ij"), -1).reshape(-1, 3)


def _sigmoid(v):
    return 0.5 * (1.0 + np.tanh(0.5 * np.asarray(v, np.float64)))


def _slope(v):
    q = _sigmoid(v)
    return q * (1.0 - q)


def _blob(ijk, bump=0.0):
    """A smooth log-density: a wide anisotropic Gaussian (thin along z), plus an optional narrow
    bump (sigma 2 cells: narrower than a stride-4 block, wide enough for its nodes to see it; one
    of 1.2 cells slips between the nodes and is missed: the check is a measurement)."""
    x = np.asarray(ijk, np.float64) - np.array([20.0, 15.0, 9.0])
    lp = 2.0 - 0.5 * ((x[:, 0] / 9.0) ** 2 + (x[:, 1] / 7.0) ** 2 + (x[:, 2] / 3.5) ** 2)
    y = np.asarray(ijk, np.float64) - np.array([10.0, 10.0, 6.0])
    return lp + bump * np.exp(-0.5 * (y**2).sum(axis=1) / 2.0**2)


def test_cubic_weights_reproduce_cubics_and_nodes():
    """Lagrange weights: every cubic exactly, at the ends (one-sided) too; nodes are themselves."""
    for m, step in ((9, 4), (4, 3), (3, 2)):
        t = np.arange((m - 1) * step + 1) / float(step)
        w = pg_adaptive.cubic_weights(t, m)
        nodes = np.arange(m, dtype=np.float64)
        for f in (lambda u: 1.0 + 0 * u, lambda u: u, lambda u: u**2 - 3 * u):
            np.testing.assert_allclose(w @ f(nodes), f(t), atol=1e-9)
        if m >= 4:
            np.testing.assert_allclose(w @ nodes**3, t**3, atol=1e-9)
        np.testing.assert_allclose(w[::step], np.eye(m), atol=1e-12)


def test_level_strides():
    """Every lattice's nodes are nodes of the next; the last is the cells."""
    assert pg_adaptive.level_strides((6, 6, 2)) == [(6, 6, 2), (3, 3, 2), (1, 1, 1)]
    assert pg_adaptive.level_strides((8, 8, 2)) == [(8, 8, 2), (4, 4, 2), (2, 2, 2), (1, 1, 1)]
    assert pg_adaptive.level_strides(5) == [(5, 5, 5), (1, 1, 1)]
    assert pg_adaptive.level_strides((4, 4, 1)) == [(4, 4, 1), (2, 2, 1), (1, 1, 1)]
    for st in ((6, 6, 2), (8, 8, 2), (12, 9, 4)):
        lv = pg_adaptive.level_strides(st)
        assert all(
            np.all(np.asarray(a) % np.asarray(b) == 0) for a, b in zip(lv[:-1], lv[1:], strict=True)
        )


def test_smooth_field_from_the_lattice_alone():
    """A smooth field: within 0.01 of the dense grid everywhere, no block refined, only the
    lattice and the screened probes evaluated (a share of the cells), each point once."""
    calls = []

    def evaluate(ijk):
        calls.append(len(ijk))
        return _blob(ijk)

    dense = _sigmoid(_blob(_cells(SHAPE))).reshape(SHAPE)
    p, stats = pg_adaptive.refine(
        evaluate, _sigmoid, _slope, SHAPE, stride=(4, 4, 2), tol=0.002, **OPTS
    )
    assert np.abs(p - dense).max() <= 0.01
    assert stats["refined_blocks"] == [0] and stats["exact_cells"] == 0
    assert stats["evaluated"] == stats["lattice"] + stats["probes"] == sum(calls)
    assert stats["evaluated"] * 15 < stats["cells"]


def test_the_probe_finds_what_the_lattice_misses():
    """A bump narrower than a block, between the lattice's nodes: the lattice alone is far off,
    the screen passes its blocks, the probe at a block's centre catches the miss, and the finer
    lattice (3, 3, 2) then the cells bring the whole grid within 0.01; the bump's cell is the
    flow's own value."""
    y0 = np.array([9.0, 9.0, 6.0])  # the centre of block (1, 1, 3) of (6, 6, 2): a probe

    def evaluate(ijk):
        y = np.asarray(ijk, np.float64) - y0
        return _blob(ijk) + 3.0 * np.exp(-0.5 * (y**2).sum(axis=1) / 2.0**2)

    dense = _sigmoid(evaluate(_cells(SHAPE))).reshape(SHAPE)
    kw: dict[str, Any] = dict(stride=(6, 6, 2), tol=0.003, **OPTS)
    loose_kw: dict[str, Any] = kw | dict(tol=10.0)
    loose, st0 = pg_adaptive.refine(evaluate, _sigmoid, _slope, SHAPE, **loose_kw)
    assert np.abs(loose - dense).max() > 0.05 and st0["refined_blocks"] == [0]
    p, stats = pg_adaptive.refine(evaluate, _sigmoid, _slope, SHAPE, **kw)
    assert stats["refined_blocks"][0] > 0 and stats["exact_cells"] > 0
    assert np.abs(p - dense).max() <= 0.01
    assert p[9, 9, 6] == dense[9, 9, 6]
    assert stats["evaluated"] < 0.5 * stats["cells"]


def test_a_bump_finer_than_the_lattice_is_found_and_evaluated():
    """A narrow bump the lattice cannot follow: without refinement the grid is far off there;
    with it, the blocks around the bump go to the finer lattices, and the whole grid is within
    0.01 from under half of its cells."""
    dense = _sigmoid(_blob(_cells(SHAPE), bump=3.0)).reshape(SHAPE)

    def evaluate(ijk):
        return _blob(ijk, bump=3.0)

    kw: dict[str, Any] = dict(stride=4, **OPTS)
    loose, _ = pg_adaptive.refine(evaluate, _sigmoid, _slope, SHAPE, tol=10.0, **kw)
    assert np.abs(loose - dense).max() > 0.05
    p, stats = pg_adaptive.refine(evaluate, _sigmoid, _slope, SHAPE, tol=0.002, **kw)
    assert stats["refined_blocks"][0] > 0 and stats["evaluated"] < 0.5 * stats["cells"]
    assert np.abs(p - dense).max() <= 0.01
    assert p[10, 10, 6] == dense[10, 10, 6]  # the bump's cell: evaluated, not interpolated


def _fin(ijk):
    """The blob plus a fin: a ridge thin across y (sigma 1.5 cells), wide along x and z."""
    c = np.asarray(ijk, np.float64)
    ridge = np.exp(-0.5 * ((c[:, 1] - 15.3) / 1.5) ** 2 - 0.5 * ((c[:, 0] - 20.0) / 9.0) ** 2)
    return _blob(ijk) + 3.0 * ridge


def test_axes_refine_across_a_thin_part_only():
    """A fin thin in y: refining every axis and refining only the axes whose 4th differences
    are large (y here) both bring the grid within 0.01; the second from fewer evaluations and
    fewer cells evaluated themselves."""
    dense = _sigmoid(_fin(_cells(SHAPE))).reshape(SHAPE)
    kw: dict[str, Any] = dict(stride=(6, 6, 2), tol=0.003, **OPTS)
    loose_kw: dict[str, Any] = kw | dict(tol=10.0)
    loose, _ = pg_adaptive.refine(_fin, _sigmoid, _slope, SHAPE, **loose_kw)
    assert np.abs(loose - dense).max() > 0.05
    every, s_every = pg_adaptive.refine(_fin, _sigmoid, _slope, SHAPE, **kw)
    some, s_some = pg_adaptive.refine(_fin, _sigmoid, _slope, SHAPE, axes=0.5, **kw)
    assert np.abs(every - dense).max() <= 0.01 and np.abs(some - dense).max() <= 0.01
    assert s_some["evaluated"] < s_every["evaluated"]
    assert s_every["exact_cells"] > 0 and s_some["exact_cells"] < s_every["exact_cells"]


def test_focus_blocks_are_exact():
    """Every cell of a block holding a focus cell is the flow's own value."""
    dense = _sigmoid(_blob(_cells(SHAPE), bump=3.0)).reshape(SHAPE)
    focus = np.zeros(SHAPE, bool)
    focus[37, 27, 17] = True  # a corner block (the last, partial one)
    focus[5, 22, 3] = True
    p, stats = pg_adaptive.refine(
        lambda ijk: _blob(ijk, bump=3.0),
        _sigmoid,
        _slope,
        SHAPE,
        stride=4,
        tol=10.0,
        focus=focus,
        **OPTS,
    )
    assert stats["refined_blocks"][0] == 2
    np.testing.assert_array_equal(p[36:, 24:28, 16:], dense[36:, 24:28, 16:])
    np.testing.assert_array_equal(p[4:8, 20:24, 0:4], dense[4:8, 20:24, 0:4])
    assert np.abs(p - dense)[20:30, 15:25, 5:10].max() > 0  # elsewhere: interpolated


def test_bad_stride():
    with pytest.raises(ValueError, match="stride"):
        pg_adaptive.refine(_blob, _sigmoid, _slope, SHAPE, stride=0, tol=0.01, **OPTS)


@pytest.mark.usefixtures("torch_one_thread")
def test_flow_against_dense_grid(tmp_path):
    """The flow (pf_small, float64, tight solver): within 0.01 of the dense grid over the whole
    grid, from a share of its cells; the same grid again at another solver chunk."""
    path = save_small_prior(tmp_path)
    cfg = settings(PriorConfig()) | TIGHT | dict(occupancy_solver="rk4:6")  # fixed steps
    prior = ShapePrior.load(path, dtype="float64", **cfg)
    latent = np.load(DATA / "pf_small_fixture.npz")["enc_mean"][0]
    target = TargetFrame.from_pose((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (10.0, 8.0, 4.0))
    n, half = 28, 3.0
    h = 2 * half / n
    spec = GridSpec(origin=np.full(3, -half + h / 2), resolution=h, shape=(n, n, n))
    dense = prior.occupancy_grid(latent, spec, target, dense=True).astype(np.float64)
    kw: dict[str, Any] = dict(
        stride=3, tol=0.002, screen=0.002, spread=3.0, order=2.5, axes=0.0, fine_tol=0.002
    )
    p = prior.occupancy_adaptive(latent, spec, target, **kw)
    stats = dict(prior.last_grid_stats)
    assert np.abs(p - dense).max() <= 0.01
    assert stats["evaluated"] <= 0.25 * stats["cells"]
    prior.chunk = 97
    again = prior.occupancy_adaptive(latent, spec, target, **kw)
    np.testing.assert_allclose(again, p, atol=1e-6)  # fixed steps: no batch dependence
    kw |= dict(axes=0.3)
    some = prior.occupancy_adaptive(latent, spec, target, **kw)
    assert np.abs(some - dense).max() <= 0.01
    prior.chunk = 1000
    np.testing.assert_allclose(
        prior.occupancy_adaptive(latent, spec, target, **kw), some, atol=1e-6
    )


def test_pipeline_grid_mode_adaptive():
    """prior.grid_mode 'adaptive': the pipeline's P_g is occupancy_adaptive on the target
    sub-grid, with the configured strides and tolerance (the default stays 'coarse')."""
    from hfrecon.config import FusionConfig
    from hfrecon.pipeline_parts import PriorSchedule, prior_grid
    from hfrecon.workspace import Workspace

    target = TargetFrame.from_pose((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (2.0, 1.0, 1.0))
    ws = Workspace(target=target, resolution=0.1, margin=0.2, scene_padding=0.2)

    class Adaptive(ShapePrior):
        def __init__(self):  # no weights: only the call is checked
            self.calls = []

        def occupancy_adaptive(self, latent, spec, target, *, focus=None, **kw):
            self.calls.append((spec.shape, kw))
            return np.ones(spec.shape, np.float32)

    cfg = PriorConfig(
        grid_mode="adaptive",
        grid_strides=(3, 4, 2),
        grid_tol=0.004,
        grid_screen=0.006,
        grid_spread=2.0,
        grid_order=3.0,
        grid_axes=0.25,
        grid_fine_tol=0.005,
    )
    schedule = PriorSchedule.from_config(cfg, FusionConfig())
    a = Adaptive()
    g = prior_grid(a, np.zeros(3), ws, schedule, lambda: np.zeros((0, 3)))
    assert g.shape == ws.target_shape() and np.all(g == 1.0)
    kw = dict(
        stride=(3, 4, 2), tol=0.004, screen=0.006, spread=2.0, order=3.0, axes=0.25, fine_tol=0.005
    )
    assert a.calls == [(ws.target_shape(), kw)]
    assert PriorConfig().grid_mode == "coarse"
