"""The RANSAC seabed fit's inner count (`ransac.ransac_plane`, issue 18) as a numba kernel, at
module level so that numba's on-disk cache holds it; imported on first use, so importing the
detector stays light."""

from __future__ import annotations

import numba
import numpy as np

from hfrecon import jit_signals

jit_signals.install()  # before the kernel compiles: Ctrl-C waits for numba


@numba.njit(cache=True, nogil=True)
def plane_score(points, n0, n1, n2, d, threshold):  # pragma: no cover (numba)
    """int((|dist| < threshold).sum()) - int((dist < -3 threshold).sum()), dist = points @ n +
    d: the points within `threshold` of the plane minus those more than 3 `threshold` under it,
    in one pass and without the (N,) temporaries (or a BLAS call per draw)."""
    far = -3 * threshold
    count = 0
    for i in range(points.shape[0]):
        dist = points[i, 0] * n0 + points[i, 1] * n1 + points[i, 2] * n2 + d
        count += np.int64(abs(dist) < threshold) - np.int64(dist < far)  # branch-free: SIMD
    return count
