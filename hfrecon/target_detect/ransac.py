"""The seabed's RANSAC plane (the detector's fit and the gate's level fit share it)."""

from __future__ import annotations

import math

import numpy as np


def ransac_plane(points, *, threshold, iterations, seed=0, max_tilt=30.0):
    """The RANSAC plane within `max_tilt` degrees of level, before any refit: (unit normal up,
    offset d, score) with n.x + d = 0, or None when no such plane was drawn. Score: inliers
    minus the points more than 3 `threshold` under it (a plane below everything scores its
    inliers; one cutting through the target fewer: points far under a seabed are impossible)."""
    rng = np.random.default_rng(seed)
    cos = math.cos(math.radians(max_tilt))
    best, best_count = None, -math.inf
    for _ in range(iterations):
        a, b, c = points[rng.choice(len(points), 3, replace=False)]
        n = np.cross(b - a, c - a)
        norm = np.linalg.norm(n)
        if norm < 1e-9:
            continue
        n = n / norm
        if n[2] < 0:
            n = -n
        if n[2] < cos:
            continue
        d = -float(n @ a)
        dist = points @ n + d
        count = int((np.abs(dist) < threshold).sum()) - int((dist < -3 * threshold).sum())
        if count > best_count:
            best_count, best = count, (n, d)
    return None if best is None else (*best, best_count)
