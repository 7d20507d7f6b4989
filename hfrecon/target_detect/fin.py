"""A one-sided view's plane of symmetry at the fin: the part that stands above the fuselage.

On a side pass the plane is put at the ridge (`unseen.ridge_y`: where the target stands highest
across the heading, strip by strip along it). On a wide fuselage the ridge is the top of what
was SEEN, not the body's top: from a sensor below the top (a320-port-near, b737-port-far-yaw: the
sensor 0.9 m above the seabed, the top 3 m) the highest seen points lie on the near flank, and
the plane lands 0.18-0.25 m toward the sensor; from above (a320-stbd-far-high-noisy) the far
flank of the top is seen and it lands 0.13 m beyond. The seen arc of a fuselage's cross-section
is no help (a circle fitted to it, strip by strip, came out 1.3-1.8 m in radius against 1.1 and
its centre 0.5-0.9 m off: the hits spread outward where the beam grazes the surface).

The fin is a thin plate IN the plane, standing above the fuselage at one end: its seen face is
half its thickness from the plane, whatever the fuselage's width. Method: in strips of `STRIP`
along the heading (each with `STRIP_MIN` points or more), the strip's top (its `TOP` height
percentile); the body's top is the median of the strips' tops (the fuselage runs most of the
length); of the strips whose top stands more than `max(RISE, RISE_SHARE x (highest - body))`
above the body, the longest run (at least `MIN_STRIPS`) is the fin; its points more than `RISE`
above the body's top, carried to the box's middle along the ridge's line (the heading may be a
few degrees off the body's axis, and the fin stands 4-8 m behind the middle), their median
across the heading is the plane (`at_fin`). Taken only within `MAX_MOVE` of the ridge: a twin
fin (f18: 1.2-1.4 m off the plane) is not on the plane, and there the ridge is kept. A flat top
(a box, a hull's deck) has no ridge and never reaches this (the free-space cost places it).
"""

from __future__ import annotations

import numpy as np

STRIP = 0.5  # m along the heading
STRIP_MIN = 20  # points a strip needs
TOP = 98.0  # a strip's top: this height percentile
RISE = 0.3  # m: a fin stands at least this far above the body's top
RISE_SHARE = 0.25  # ... and this share of the highest strip's rise above it
MIN_STRIPS = 2  # strips the fin's run needs
MIN_POINTS = 20  # fin points needed
MAX_MOVE = 0.4  # m: the fin's plane replaces the ridge only this near it


def fin_points(local) -> np.ndarray | None:
    """Mask of the cluster's (M, 3; x along the heading, z up) fin points (see the module
    docstring), None when there is no fin."""
    x, z = local[:, 0], local[:, 2]
    edges = np.arange(float(x.min()), float(x.max()) + STRIP, STRIP)
    if len(edges) < 3:
        return None
    k = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, len(edges) - 2)
    tops = np.full(len(edges) - 1, -np.inf)
    for i in range(len(edges) - 1):
        m = k == i
        if m.sum() >= STRIP_MIN:
            tops[i] = np.percentile(z[m], TOP)
    good = np.isfinite(tops)
    if good.sum() < 3:
        return None
    body = float(np.median(tops[good]))
    cut = body + max(RISE, RISE_SHARE * (float(tops[good].max()) - body))
    best, start, run, run_start = 0, 0, 0, 0
    for i, over in enumerate(tops > cut):
        run = run + 1 if over else 0
        if run == 1:
            run_start = i
        if run > best:
            best, start = run, run_start
    if best < MIN_STRIPS:
        return None
    mask = (k >= start) & (k < start + best) & (z > body + RISE)
    return mask if mask.sum() >= MIN_POINTS else None


def at_fin(local, ridge: float, slope: float | None) -> float:
    """The plane at local x = 0: the fin's (`fin_points`' median y, carried to x = 0 along the
    ridge's line, `unseen.ridge_slope`: the heading may be a few degrees off the body's axis and
    the fin stands 4-8 m behind the middle) when within `MAX_MOVE` of the `ridge`, else the
    ridge. `slope`: the ridge line's dy/dx (None: none, 0 taken)."""
    m = fin_points(local)
    if m is None:
        return ridge
    y = float(np.median(local[m, 1] - (slope or 0.0) * local[m, 0]))
    if abs(y - ridge) > MAX_MOVE:
        return ridge
    return y


ELEV_STRIPS = 24  # strips along the heading for the body's top (`view_elevation`)
ELEV_TOP = 95.0  # a strip's top: this height percentile


def view_elevation(local, origins_local, ridge: float, up=None) -> float:
    """The sensor's elevation (deg) above the body's top, seen from the ridge: atan of the
    sensors' median height above the body's top (the median over `ELEV_STRIPS` strips along
    the heading of each strip's `ELEV_TOP` height percentile) over their median distance
    across the heading from the ridge `ridge`. `local`: the cluster (M, 3; x along the
    heading, z up); `origins_local`: the sensor origin of every measured point, same frame;
    `up`: the world's up in that frame (a rolled box's z is not; None: z).

    Low (a few degrees), the beam grazes the fuselage's top: no hits come back from its far
    half, the ridge (the top of what was seen) lies on the near flank and the plane with it
    (a320-port-near 3.9 deg: 0.18 m toward the sensor, b737-port-far-yaw 4.1 deg: 0.24 m;
    the suite's other side passes are seen from 6.2 deg up or more, their ridges within
    0.06 m): the fin, a plate seen face on, holds the plane there."""
    up = np.array([0.0, 0.0, 1.0]) if up is None else np.asarray(up, float)
    x, z, z_org = local[:, 0], local @ up, origins_local @ up
    edges = np.linspace(float(x.min()), float(x.max()), ELEV_STRIPS + 1)
    k = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, ELEV_STRIPS - 1)
    tops = [np.percentile(z[k == i], ELEV_TOP) for i in range(ELEV_STRIPS) if (k == i).sum() > 20]
    if not tops:
        return 90.0
    rise = float(np.median(z_org)) - float(np.median(tops))
    across = float(np.median(np.abs(origins_local[:, 1] - ridge)))
    return float(np.degrees(np.arctan2(rise, max(across, 1e-9))))
