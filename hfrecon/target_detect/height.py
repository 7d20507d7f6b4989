"""The box's height when the sensor never looked above the target's top.

A side pass at the sensor's altitude sees nothing above the highest beam: on the suite's near
passes (sensor 3.8 m up, beams up to ~2 deg below level) every target's seen top stopped at
3.4-4.2 m whatever its true height (4.4-6.3 m), so the percentile box was 34-45 % short. Such a
top is a lower bound only ("censored"); the height then comes from the length, whose ratio to it
is steady across aircraft and hulls."""

from __future__ import annotations

import numpy as np

ELEVATION_QUANTILE = 99.9  # the highest beam the log used (a few stray hits do not set it)


def top_censored(cluster, cluster_origins, all_points, all_origins, *, band, share):
    """True when at least `share` of the cluster's points lie within `band` (m) of the highest
    height the sensor's highest beam reached at their range from the origin they were seen
    from: the target may go on above what was seen."""
    v = all_points - all_origins
    elevation = np.arctan2(v[:, 2], np.hypot(v[:, 0], v[:, 1]))
    top_beam = float(np.percentile(elevation, ELEVATION_QUANTILE))
    dist = np.hypot(*(cluster[:, :2] - cluster_origins[:, :2]).T)
    ceiling = cluster_origins[:, 2] + dist * np.tan(top_beam)
    return bool(np.mean(cluster[:, 2] > ceiling - band) >= share)


def censored_height(seen_height, length, *, ratio):
    """The height of a box whose top was not seen: at least the seen one, else `ratio` x length."""
    return max(float(seen_height), ratio * float(length))


def censored_ratio(local, ratio: float, flat_ratio: float) -> float:
    """The height-to-length ratio of a censored box: `flat_ratio` where the target has a flat
    top (no ridge: a hull's deck, a box; `unseen.ridge_strips` finds the highest points spread
    across it; `local` the cluster in the box frame, x along the heading, z up) and
    `flat_ratio` > 0, else `ratio`. On the suite's detected boxes a hull needs 0.27 x the
    detected length (ship-port), the censored aircraft 0.29-0.41."""
    if flat_ratio <= 0:
        return ratio
    from hfrecon.target_detect.unseen import ridge_strips

    return flat_ratio if ridge_strips(local) is None else ratio
