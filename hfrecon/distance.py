"""Exact Euclidean distance transforms of 3-D grids (issue 18): the distance, in cells, from each
cell to the nearest zero cell, the values of `scipy.ndimage.distance_transform_edt` bit for bit
(both are the square root of the same integer sum of squares) at a tenth of its time: the
separable lower-envelope algorithm of Felzenszwalb and Huttenlocher ("Distance transforms of
sampled functions", Theory of Computing 8, 2012) in integers, one pass per axis, with no
feature transform. `tie_break` reads two of them over the target box on the final result."""

from __future__ import annotations

import numpy as np

_KERNEL = None


def _kernel():
    """The numba kernel, compiled on first use (keeps import light)."""
    global _KERNEL
    if _KERNEL is None:
        import numba

        from hfrecon import jit_signals

        jit_signals.install()  # before the kernel compiles: Ctrl-C waits for numba

        @numba.njit(cache=True, nogil=True)
        def envelope(f, n, out, v, z, inf):  # pragma: no cover (numba)
            # out[p] = min_q (p - q)^2 + f[q] over the finite f[q] (inf: none)
            k = -1
            for q in range(n):
                fq = f[q]
                if fq >= inf:
                    continue
                while k >= 0:
                    r = v[k]
                    s = ((fq + q * q) - (f[r] + r * r)) / (2.0 * q - 2.0 * r)
                    if s <= z[k]:
                        k -= 1
                    else:
                        break
                if k < 0:
                    k = 0
                    v[0] = q
                    z[0] = -np.inf
                else:
                    r = v[k]
                    s = ((fq + q * q) - (f[r] + r * r)) / (2.0 * q - 2.0 * r)
                    k += 1
                    v[k] = q
                    z[k] = s
                z[k + 1] = np.inf
            if k < 0:
                for p in range(n):
                    out[p] = inf
                return
            j = 0
            for p in range(n):
                while z[j + 1] < p:
                    j += 1
                r = v[j]
                out[p] = (p - r) * (p - r) + f[r]

        @numba.njit(cache=True, nogil=True)
        def squared(zero):  # pragma: no cover (numba)
            nx, ny, nz = zero.shape
            inf = np.int64(1) << 62
            d = np.empty((nx, ny, nz), np.int64)
            for i in range(nx):  # along z: the distance to the nearest zero on the line
                for j in range(ny):
                    last = -1
                    for k in range(nz):
                        if zero[i, j, k]:
                            last = k
                            d[i, j, k] = 0
                        else:
                            d[i, j, k] = k - last if last >= 0 else inf
                    last = -1
                    for k in range(nz - 1, -1, -1):
                        if zero[i, j, k]:
                            last = k
                        elif last >= 0 and last - k < d[i, j, k]:
                            d[i, j, k] = last - k
                    for k in range(nz):
                        if d[i, j, k] < inf:
                            d[i, j, k] = d[i, j, k] * d[i, j, k]
            m = max(nx, ny)
            f = np.empty(m, np.int64)
            out = np.empty(m, np.int64)
            v = np.empty(m, np.int64)
            z = np.empty(m + 1, np.float64)
            for i in range(nx):  # along y
                for k in range(nz):
                    for j in range(ny):
                        f[j] = d[i, j, k]
                    envelope(f, ny, out, v, z, inf)
                    for j in range(ny):
                        d[i, j, k] = out[j]
            for j in range(ny):  # along x
                for k in range(nz):
                    for i in range(nx):
                        f[i] = d[i, j, k]
                    envelope(f, nx, out, v, z, inf)
                    for i in range(nx):
                        d[i, j, k] = out[i]
            return d

        _KERNEL = squared
    return _KERNEL


def distance_to_zero(grid: np.ndarray) -> np.ndarray:
    """float64 distance (cells) from every cell of the 3-D `grid` to the nearest cell that is
    zero (False): `scipy.ndimage.distance_transform_edt(grid)`'s values. A grid without a zero
    cell, or not 3-D, goes to scipy itself (its result there is its own convention)."""
    from scipy.ndimage import distance_transform_edt

    a = np.asarray(grid)
    zero = np.ascontiguousarray(a == 0)
    if a.ndim != 3 or a.size == 0 or not zero.any():
        return np.asarray(distance_transform_edt(a), np.float64)
    return np.sqrt(_kernel()(zero).astype(np.float64))
