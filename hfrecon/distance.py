"""Exact Euclidean distance transforms of 3-D grids (issue 18): the distance, in cells, from each
cell to the nearest zero cell, the values of `scipy.ndimage.distance_transform_edt` bit for bit
(both are the square root of the same integer sum of squares) at a tenth of its time: the
separable lower-envelope algorithm of Felzenszwalb and Huttenlocher ("Distance transforms of
sampled functions", Theory of Computing 8, 2012) in integers, one pass per axis, with no
feature transform. `tie_break` reads two of them over the target box on the final result."""

from __future__ import annotations

import numpy as np


def distance_to_zero(grid: np.ndarray) -> np.ndarray:
    """float64 distance (cells) from every cell of the 3-D `grid` to the nearest cell that is
    zero (False): `scipy.ndimage.distance_transform_edt(grid)`'s values. A grid without a zero
    cell, or not 3-D, goes to scipy itself (its result there is its own convention)."""
    from scipy.ndimage import distance_transform_edt

    a = np.asarray(grid)
    zero = np.ascontiguousarray(a == 0)
    if a.ndim != 3 or a.size == 0 or not zero.any():
        return np.asarray(distance_transform_edt(a), np.float64)
    from hfrecon.out_kernels import edt_squared

    return np.sqrt(edt_squared(zero).astype(np.float64))
