"""A flat-topped one-sided view's heading along its seen flank.

The heading of a one-sided view is turned onto the ridge's line (`unseen.along_ridge`): the top
of a fuselage runs along the heading. A flat top (a box, a hull's deck and superstructure) has
no ridge, and its heading stays the footprint's arm, found on a 1-degree grid and skewed by
what the sensor saw (ship-port 2.0 deg off). The side of a hull or a box that faces the sensor
is a wall along the heading: in strips along the heading, the wall's edge toward the sensor
(the strip's `EDGE` percentile of the cross position, toward the sensor) lies on a line
parallel to the heading. Only the middle of the length is used (`detect.flank_yaw`: the share
of the seen length), where a hull's sides are parallel (its bow and stern taper).

The middle of the seen length is not where a hull's parallel body is: ship-port's wall runs
straight from its stern to 2 m before the middle, then tapers to the bow, so the middle share
reads part of the taper (0.3 deg off at 0.4). `outer_flank_slope` (`detect.flank_outer`): the
strips over the whole seen length; the line through their edges (Theil-Sen) is refitted on the
strips whose edge lies no more than `tol` m inside it, until they stay the same: a taper only
ever falls AWAY from the sensor, so the strips it holds leave the fit and the wall's stay.
"""

from __future__ import annotations

import numpy as np

from hfrecon.target_detect.theil_sen import theil_sen

STRIPS = 16  # strips along the middle of the length
STRIP_MIN = 30  # points a strip needs
EDGE = 95.0  # the wall's edge: this percentile of the cross position toward the sensor
MIN_STRIPS = 6  # strips the line needs


def flank_slope(local, near: float, middle: float) -> float | None:
    """dy/dx of the seen flank of the cluster (M, 3; x along the heading, y across): the
    Theil-Sen slope of the strips' edges toward the sensor (`near`: +1 when the sensor is on
    the +y side, else -1) over the `middle` share of the seen length (its 2-98 % extent).
    None with fewer than `MIN_STRIPS` strips of `STRIP_MIN` points, or `middle` <= 0."""
    if middle <= 0:
        return None
    x = np.asarray(local, float)[:, 0]
    y = np.asarray(local, float)[:, 1]
    lo, hi = (float(v) for v in np.percentile(x, [2.0, 98.0]))
    cut = 0.5 * (1.0 - min(middle, 1.0)) * (hi - lo)
    edges = np.linspace(lo + cut, hi - cut, STRIPS + 1)
    xs, ys = [], []
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        m = (x >= a) & (x < b)
        if m.sum() < STRIP_MIN:
            continue
        xs.append(0.5 * float(a + b))
        ys.append(near * float(np.percentile(near * y[m], EDGE)))
    if len(xs) < MIN_STRIPS:
        return None
    return theil_sen(xs, ys)[0]


OUTER_STRIPS = 24  # strips along the whole seen length (`outer_flank_slope`)
OUTER_ROUNDS = 6


def outer_flank_slope(local, near: float, tol: float) -> float | None:
    """dy/dx of the outermost straight run of the seen flank (the wall's edge toward the
    sensor, `near` as in `flank_slope`): the strips' edges over the 2-98 % seen length, the
    Theil-Sen line refitted on the strips whose edge lies at most `tol` m inside it (away
    from the sensor: a hull's tapering bow and stern). None with fewer than `MIN_STRIPS`
    strips (or kept strips), or `tol` <= 0."""
    if tol <= 0:
        return None
    x = np.asarray(local, float)[:, 0]
    y = np.asarray(local, float)[:, 1]
    lo, hi = (float(v) for v in np.percentile(x, [2.0, 98.0]))
    edges = np.linspace(lo, hi, OUTER_STRIPS + 1)
    xs, ys = [], []
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        m = (x >= a) & (x < b)
        if m.sum() >= STRIP_MIN:
            xs.append(0.5 * float(a + b))
            ys.append(near * float(np.percentile(near * y[m], EDGE)))
    if len(xs) < MIN_STRIPS:
        return None
    xa, ya = np.asarray(xs), np.asarray(ys)
    keep = np.ones(len(xa), bool)
    slope = 0.0
    for _ in range(OUTER_ROUNDS):
        slope, intercept = theil_sen(xa[keep], ya[keep])
        inside = near * (ya - (slope * xa + intercept))
        kept = inside >= -tol
        if kept.sum() < MIN_STRIPS or bool((kept == keep).all()):
            break
        keep = kept
    return slope
