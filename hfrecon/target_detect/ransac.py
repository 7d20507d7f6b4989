"""The seabed's RANSAC plane (the detector's fit and the gate's level fit share it)."""

from __future__ import annotations

import math

import numpy as np


def ransac_plane(points, *, threshold, iterations, seed=0, max_tilt=30.0):
    """The RANSAC plane within `max_tilt` degrees of level, before any refit: (unit normal up,
    offset d, score) with n.x + d = 0, or None when no such plane was drawn. Score: inliers
    minus the points more than 3 `threshold` under it (a plane below everything scores its
    inliers; one cutting through the target fewer: points far under a seabed are impossible).

    Issue 18: the draws come first (the generator serves nothing else here, so they are the
    same triples), their normals are crossed in one call (elementwise: the same bits as one by
    one), and each candidate's score is counted in one pass of a numba kernel
    (`_ransac_kernels.plane_score`) instead of numpy's temporaries and a threaded BLAS product
    per draw (0.05 -> ~0.015 CPU s a fit of 20,000 points, 400 draws: one per gate run)."""
    from hfrecon.target_detect._ransac_kernels import plane_score

    rng = np.random.default_rng(seed)
    cos = math.cos(math.radians(max_tilt))
    points = np.ascontiguousarray(points, dtype=np.float64)
    m = len(points)
    picks = [rng.choice(m, 3, replace=False) for _ in range(iterations)]
    if not picks:
        return None
    a, b, c = np.moveaxis(points[np.asarray(picks)], 1, 0)
    normals = np.cross(b - a, c - a)
    best, best_count = None, -math.inf
    for k in range(len(normals)):
        n = normals[k]
        norm = np.linalg.norm(n)
        if norm < 1e-9:
            continue
        n = n / norm
        if n[2] < 0:
            n = -n
        if n[2] < cos:
            continue
        d = -float(n @ a[k])
        count = plane_score(points, float(n[0]), float(n[1]), float(n[2]), d, float(threshold))
        if count > best_count:
            best_count, best = count, (n, d)
    return None if best is None else (*best, best_count)
