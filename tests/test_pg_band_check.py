"""The a-posteriori check after the band hierarchy (issue 18, `pg_band.verify`,
docs/dev-notes/issue-18-pg-22.md)."""

from typing import Any

import numpy as np
from test_pg_adaptive import OPTS, SHAPE, _cells, _sigmoid, _slope
from test_pg_band_adaptive import _field, _shell

from hfrecon.prior import pg_adaptive

BAND = _shell(SHAPE, (20.0, 15.0, 9.0), (11.0, 7.0, 3.5))
DENSE = _sigmoid(_field(_cells(SHAPE))).reshape(SHAPE)
KW: dict[str, Any] = dict(stride=(6, 6, 2), tol=0.003, band=BAND, **OPTS)
# no probes (screen 9): the first lattice alone, which misses the bump by > 0.1
BLIND: dict[str, Any] = KW | dict(screen=9.0)
CHECK = ([(6, 6, 2)], 0.003)


def _counting():
    seen: list[np.ndarray] = []

    def evaluate(ijk):
        seen.append(np.asarray(ijk).copy())
        return _field(ijk)

    return evaluate, seen


def test_no_check_is_the_band_scheme():
    a, sa = pg_adaptive.refine(_field, _sigmoid, _slope, SHAPE, **KW)
    b, sb = pg_adaptive.refine(_field, _sigmoid, _slope, SHAPE, check=None, **KW)
    np.testing.assert_array_equal(a, b)
    assert sa == sb and "checks" not in sa
    box: dict[str, Any] = KW | dict(band=None)
    c, sc = pg_adaptive.refine(_field, _sigmoid, _slope, SHAPE, check=CHECK, **box)
    d, _ = pg_adaptive.refine(_field, _sigmoid, _slope, SHAPE, **box)
    np.testing.assert_array_equal(c, d)  # no band: no check
    assert "checks" not in sc


def test_check_finds_what_the_lattice_missed():
    """Without probes the lattice misses the bump by > 0.1; the check (one band cell a
    (6, 6, 2) block that meets the band) finds the blocks that miss there and evaluates their
    band cells: the band's max error down > 5x (a check is one cell a block: not a bound);
    each point evaluated once and counted; every cell evaluated holds the flow's value, a
    failed block's band cells all evaluated."""
    blind, _ = pg_adaptive.refine(_field, _sigmoid, _slope, SHAPE, **BLIND)
    before = np.abs(blind - DENSE)[BAND].max()
    assert before > 0.1
    evaluate, seen = _counting()
    p, st = pg_adaptive.refine(evaluate, _sigmoid, _slope, SHAPE, check=CHECK, **BLIND)
    err = np.abs(p - DENSE)
    assert err[BAND].max() < before / 5.0
    pts = np.concatenate(seen)
    assert len(np.unique(pts, axis=0)) == len(pts) == st["evaluated"]
    inb = pg_adaptive._block_max(BAND.astype(np.float64), (6, 6, 2)) > 0
    assert st["checks"] <= inb.sum() and 0 < st["check_failed"][0] < st["checks"]
    hit = np.zeros(SHAPE, bool)
    inside = np.all(pts < np.asarray(SHAPE), axis=1)
    hit[tuple(pts[inside].T)] = True
    assert err[hit].max() < 1e-12
    done = pg_adaptive._block_max((BAND & ~hit).astype(np.float64), (6, 6, 2)) == 0
    assert (done & inb).sum() >= st["check_failed"][0]


def test_check_on_the_hierarchy_costs_its_checks():
    """On the hierarchy (tol 0.003), which holds 0.01 here: no check fails, the check costs one
    evaluation a band block with a band cell not evaluated, and changes only those cells."""
    a, sa = pg_adaptive.refine(_field, _sigmoid, _slope, SHAPE, **KW)
    b, sb = pg_adaptive.refine(_field, _sigmoid, _slope, SHAPE, check=CHECK, **KW)
    assert sb["check_failed"] == [0] and sb["evaluated"] == sa["evaluated"] + sb["checks"]
    assert (a != b).sum() <= sb["checks"] and np.abs(b - DENSE)[BAND].max() <= 0.01


def test_two_level_check():
    """Levels (6, 6, 2) then (3, 3, 2): a failed block's sub-blocks are checked before their
    band cells are evaluated: fewer evaluations than one level here (measured on the logs to
    let more through, docs/dev-notes/issue-18-pg-22.md)."""
    _, s1 = pg_adaptive.refine(_field, _sigmoid, _slope, SHAPE, check=CHECK, **BLIND)
    two = ([(6, 6, 2), (3, 3, 2)], 0.003)
    _, s2 = pg_adaptive.refine(_field, _sigmoid, _slope, SHAPE, check=two, **BLIND)
    assert len(s2["check_failed"]) == 2 and s2["check_failed"][0] == s1["check_failed"][0]
    assert s2["evaluated"] < s1["evaluated"]
