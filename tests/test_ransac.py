"""The seabed's RANSAC plane (`target_detect.ransac`, issue 18): its kernel's count and the
whole fit are numpy's of before, bit for bit."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hfrecon.target_detect._ransac_kernels import plane_score
from hfrecon.target_detect.ransac import ransac_plane


def _numpy_ransac(points, *, threshold, iterations, seed=0, max_tilt=30.0):
    """The fit as it was written before the kernel (one draw at a time, numpy's count)."""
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


def _scene(seed: int, n: int) -> np.ndarray:
    """A tilted, noisy seabed with a box-shaped target on it and some points far under it."""
    rng = np.random.default_rng(seed)
    xy = rng.uniform(-10, 10, (n, 2))
    z = 0.05 * xy[:, 0] - 0.03 * xy[:, 1] + rng.normal(0, 0.04, n)
    pts = np.column_stack([xy, z])
    k = n // 4
    pts[:k, 2] += rng.uniform(0.2, 3.0, k)  # the target
    pts[k : k + 20, 2] -= 2.0  # speckle under the seabed
    return pts


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_plane_score_is_numpys_count(seed):
    pts = _scene(seed, 4000)
    rng = np.random.default_rng(seed + 10)
    for _ in range(20):
        n = rng.normal(size=3)
        n /= np.linalg.norm(n)
        d = float(rng.normal())
        for thr in (0.05, 0.1, 0.3):
            dist = pts @ n + d
            want = int((np.abs(dist) < thr).sum()) - int((dist < -3 * thr).sum())
            nx, ny, nz = (float(v) for v in n)
            assert plane_score(pts, nx, ny, nz, d, thr) == want


@pytest.mark.parametrize("seed", [0, 3])
@pytest.mark.parametrize("threshold, tilt", [(0.1, 30.0), (0.15, 10.0), (0.05, 30.0)])
def test_ransac_plane_is_the_numpy_fit_bit_for_bit(seed, threshold, tilt):
    for n in (3, 50, 3000, 12_000):  # Floyd's draws at any size; a tiny cloud
        pts = _scene(seed + n, n)
        want = _numpy_ransac(pts, threshold=threshold, iterations=200, seed=seed, max_tilt=tilt)
        got = ransac_plane(pts, threshold=threshold, iterations=200, seed=seed, max_tilt=tilt)
        assert (got is None) == (want is None)
        if want is not None:
            assert got is not None
            assert got[0].tobytes() == want[0].tobytes()
            assert got[1] == want[1] and got[2] == want[2]


def test_ransac_plane_without_draws_or_level_planes():
    pts = _scene(0, 100)
    assert ransac_plane(pts, threshold=0.1, iterations=0) is None
    wall = np.column_stack([np.zeros(50), np.arange(50.0), np.arange(50.0) % 7])  # vertical
    assert ransac_plane(wall, threshold=0.1, iterations=50) is None
    assert _numpy_ransac(wall, threshold=0.1, iterations=50) is None
