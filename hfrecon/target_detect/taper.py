"""The nose/tail evidence of the footprint's shape: which end of the target stands higher.

An aircraft's tallest part is its fin, at the tail; a fuselage tapers to the nose. Along the
heading axis the upper envelope of the target's heights (a high percentile of the heights
above the seabed in strips across the heading) is therefore higher at the tail end than at the
nose end. The cue is the mean envelope over the rear part minus that over the front part, over
the envelope's highest value: > 0 when the tall end is at the detection's -x (the nose at +x),
< 0 when it is at +x. It is independent of the prior (geometry only) and is read on one-sided
views and from around alike; a flat top (a box, a censored top cut at one height) gives ~0.

On the 21 suite dives + the sample side pass (the detection's own axis) the cue was >= 0.04 in
size and of the right sign on every aircraft whose fuselage axis was found (0.065-0.21), and
below 0.04 on the side pass (its top cut by the highest beam), the two orbits and the
lawnmower of a low-wing single (docs/target.md): a weak cue is no evidence.
"""

from __future__ import annotations

import numpy as np

from hfrecon.geometry import rpy_matrix

ENVELOPE_PERCENTILE = 95.0  # the envelope: this percentile of the heights in a strip
STRIPS = 12  # strips along the heading (between the 1st and 99th percentiles of x)
END_STRIPS = 4  # the front / rear part: this many strips at each end
MIN_STRIP_POINTS = 5  # a strip with fewer points has no envelope


def envelope(heights: np.ndarray, u: np.ndarray) -> np.ndarray:
    """(STRIPS,) the upper envelope of `heights` along u in [-1, 1] (nan: too few points)."""
    edges = np.linspace(-1.0, 1.0, STRIPS + 1)
    out = np.full(STRIPS, np.nan)
    for i, (a, b) in enumerate(zip(edges[:-1], edges[1:], strict=True)):
        m = (u >= a) & (u < b)
        if m.sum() >= MIN_STRIP_POINTS:
            out[i] = np.percentile(heights[m], ENVELOPE_PERCENTILE)
    return out


def fin_cue(points, center, rpy_deg, seabed_normal, seabed_offset) -> float:
    """The tail-high cue of `points` (the target cluster, world) in the box frame (`center`,
    `rpy_deg`): > 0 when the detection's -x end stands higher (nose at +x), relative to the
    envelope's top; 0 when it cannot be read (too few points along the heading)."""
    p = np.asarray(points, float)
    if len(p) < 2 * END_STRIPS * MIN_STRIP_POINTS:
        return 0.0
    x = (p - np.asarray(center, float)) @ rpy_matrix(rpy_deg)[:, 0]
    h = p @ np.asarray(seabed_normal, float) + float(seabed_offset)
    x0, x1 = np.percentile(x, [1.0, 99.0])
    if x1 - x0 <= 1e-6:
        return 0.0
    env = envelope(h, (x - 0.5 * (x0 + x1)) / (0.5 * (x1 - x0)))
    rear, front = env[:END_STRIPS], env[-END_STRIPS:]
    top = np.nanmax(env) if np.isfinite(env).any() else np.nan
    if not (np.isfinite(rear).any() and np.isfinite(front).any()) or not top > 0:
        return 0.0
    return float((np.nanmean(rear) - np.nanmean(front)) / top)


def detection_cue(det) -> float:
    """`fin_cue` of a detection's cluster in its own box frame."""
    return fin_cue(det.points, det.center, det.rpy_deg, det.seabed_normal, det.seabed_offset)
