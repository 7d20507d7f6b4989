"""P_g at cell resolution where it matters (issue 18): the flow costs ~0.6 ms a point on one
core, so a dense grid at the output resolution (1.2 M cells for a 15 m aircraft at 0.1 m) is out
of reach, and most of it is flat anyway (empty water, or the inside of the shape).

`refine` starts from a coarse P_g (evaluated exactly at the centres of a coarser lattice, then
trilinear at the fine cells) and evaluates the flow exactly at the fine cells

- in the focus band (cells near the measured and mirrored surface, where the Hilbert map and the
  mirror have something to say and the fusion decides), unless the coarse P_g around is below
  `tol` at every corner (the prior says nothing there);
- inside every coarse cell where the interpolation is off: a cell whose eight corners are not
  flat (spread > `tol`) is probed at its middle (where trilinear interpolation errs most) and,
  when the flow there differs from the interpolation by more than `tol`, evaluated whole (the
  prior's own surface, where P_g bends faster than the coarse lattice can follow);

then grows the evaluated set like the sparse grid grows its rim: wherever an evaluated cell's exact
value differs from the interpolated one by more than `tol`, its 26 neighbours are evaluated too.
At the end every cell left interpolated is fenced off by evaluated cells where the interpolation
was within `tol` of the flow, inside coarse cells that were flat to `tol`."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy import ndimage

NEIGHBOURS = np.ones((3, 3, 3), bool)


def coarse_cell_index(fine_shape, fine_res: float, coarse_res: float) -> list[np.ndarray]:
    """Per axis, the coarse cell (between coarse centres c and c + 1) each fine centre lies in;
    both lattices share their first centre (`hfrecon.workspace.coarse_spec`)."""
    ratio = float(fine_res) / float(coarse_res)
    return [np.floor(np.arange(n) * ratio + 1e-9).astype(np.int64) for n in fine_shape]


def corner_stats(coarse: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(spread, max) over the eight corners of each coarse cell, shape (n - 1) per axis (at
    least 1: a one-centre axis has one degenerate cell)."""
    c = np.asarray(coarse, np.float64)
    c = np.pad(c, [(0, 1) if n == 1 else (0, 0) for n in c.shape], mode="edge")
    hi = ndimage.maximum_filter(c, size=2, mode="nearest", origin=-1)[:-1, :-1, :-1]
    lo = ndimage.minimum_filter(c, size=2, mode="nearest", origin=-1)[:-1, :-1, :-1]
    return hi - lo, hi


def _middles(cell_of: list[np.ndarray], n_cells) -> list[np.ndarray]:
    """Per axis, the fine index nearest the middle of each coarse cell (-1: no fine centre)."""
    out = []
    for cells, n in zip(cell_of, n_cells, strict=True):
        mid = np.full(n, -1, np.int64)
        for c in range(n):
            hold = np.flatnonzero(cells == c)
            if len(hold):
                mid[c] = hold[len(hold) // 2]
        out.append(mid)
    return out


def refine(
    evaluate: Callable[[np.ndarray], np.ndarray],
    interpolated: np.ndarray,
    coarse: np.ndarray,
    cell_of: list[np.ndarray],
    focus: np.ndarray,
    *,
    tol: float,
    grow: bool = True,
) -> tuple[np.ndarray, dict]:
    """(fine P_g float64, stats): `interpolated` (the coarse P_g at the fine cells) with exact
    values where it matters. `evaluate(flat indices) -> P_g` runs the flow; `coarse` holds the
    coarse values, `cell_of` the coarse cell of each fine index per axis, `focus` the band.

    Coarse cells whose corners are neither all below `tol` nor flat to `tol` are probed at
    their middle fine cell (where trilinear interpolation errs most); those where the probe is
    off by more than `tol` are evaluated whole. With `grow` False only the band is evaluated
    (no probes, no rim, not even the quiet cells skipped): the cost is the band's cells, the error
    inside it the solver's, outside it the coarse grid's."""
    shape = interpolated.shape
    spread, top = corner_stats(coarse)
    ix = [np.minimum(c, n - 1) for c, n in zip(cell_of, spread.shape, strict=True)]
    grid_ix = np.ix_(*ix)
    p = np.array(interpolated, np.float64)
    done = np.zeros(shape, bool)
    candidates = np.argwhere((spread > tol) & (top >= tol))
    if not grow:
        candidates = candidates[:0]
    mids = _middles(ix, spread.shape)
    probe = np.stack([mids[a][candidates[:, a]] for a in range(3)], axis=1)
    ok = np.all(probe >= 0, axis=1)
    candidates, probe = candidates[ok], probe[ok]
    rough = np.zeros(spread.shape, bool)
    if len(probe):
        flat = np.asarray(np.ravel_multi_index(tuple(probe.T), shape), np.int64)
        p.flat[flat] = evaluate(flat)
        done.flat[flat] = True
        off = np.abs(p.flat[flat] - interpolated.flat[flat]) > tol
        rough[tuple(candidates[off].T)] = True
    # every coarse corner says "nothing here" (without growth nothing would catch a miss: none)
    quiet = (top[grid_ix] < tol) if grow else np.zeros(shape, bool)
    todo = (rough[grid_ix] | (np.asarray(focus, bool) & ~quiet)) & ~done
    rounds = 1
    while todo.any():
        idx = np.flatnonzero(todo)
        p.flat[idx] = evaluate(idx)
        done |= todo
        rounds += 1
        if not grow:
            break
        off = done & (np.abs(p - interpolated) > tol)
        todo = ndimage.binary_dilation(off, NEIGHBOURS) & ~done
    stats = dict(
        cells=int(p.size),
        evaluated=int(done.sum()),
        rounds=rounds,
        probed=len(probe),
        rough=int(rough.sum()),
        focus=int((focus & ~quiet).sum()),
    )
    return p, stats


def focus_band(points: np.ndarray, origin, resolution: float, shape, width: float) -> np.ndarray:
    """(shape) bool: cells whose centre lies within about `width` of one of the (N, 3) points
    (cells holding a point, grown by a ball of round(width / resolution) cells)."""
    mask = np.zeros(shape, bool)
    if len(points) == 0:
        return mask
    ijk = np.rint((np.asarray(points, np.float64) - origin) / resolution).astype(np.int64)
    ok = np.all((ijk >= 0) & (ijk < np.asarray(shape)), axis=1)
    mask[tuple(ijk[ok].T)] = True
    r = int(round(width / resolution))
    if r > 0:
        g = np.arange(-r, r + 1)
        ball = (g[:, None, None] ** 2 + g[None, :, None] ** 2 + g[None, None, :] ** 2) <= r * r
        mask = ndimage.binary_dilation(mask, ball)
    return mask


def band_index(points: np.ndarray, origin, resolution: float, shape, width: float) -> np.ndarray:
    """The sorted flat indices of `focus_band`'s cells, from the points' cells and the ball's
    offsets (no pass over the whole grid: a few cells a point)."""
    shape = np.asarray(shape, np.int64)
    ijk = np.rint((np.asarray(points, np.float64) - origin) / resolution).astype(np.int64)
    ijk = ijk[np.all((ijk >= 0) & (ijk < shape), axis=1)]
    r = int(round(width / resolution))
    g = np.arange(-r, r + 1)
    off = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)
    off = off[(off**2).sum(axis=1) <= r * r]
    cells = np.unique(ijk, axis=0).reshape(-1, 1, 3) + off[None]
    cells = cells.reshape(-1, 3)
    cells = cells[np.all((cells >= 0) & (cells < shape), axis=1)]
    return np.unique(np.ravel_multi_index(tuple(cells.T), tuple(int(n) for n in shape)))


_CORNERS = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)], np.int64)


def on_sublattice(
    evaluate: Callable[[np.ndarray], np.ndarray],
    where: np.ndarray,
    origin,
    resolution: float,
    stride: int,
) -> tuple[np.ndarray, int]:
    """(P_g at the cells of `where`, in np.flatnonzero order; how many points `evaluate`
    (world points (M, 3) -> (M,)) ran at): with `stride` 1 the flow at every cell, otherwise
    at the centres of every `stride`-th cell per axis (the lattice of cell 0) that some cell of
    `where` interpolates from, trilinear in between (cells on the lattice: exact)."""
    ijk = np.argwhere(np.asarray(where, bool))
    origin = np.asarray(origin, np.float64)
    if stride <= 1 or len(ijk) == 0:
        return np.asarray(evaluate(origin + ijk * resolution), np.float64), len(ijk)
    lo = ijk // stride
    frac = (ijk - lo * stride) / float(stride)
    w = np.prod(np.where(_CORNERS[None] == 1, frac[:, None], 1.0 - frac[:, None]), axis=2)
    corner = lo[:, None, :] + _CORNERS[None]  # (N, 8, 3) lattice nodes
    used = w > 0
    nodes, inv = np.unique(corner[used], axis=0, return_inverse=True)
    vals = np.asarray(evaluate(origin + nodes * (stride * resolution)), np.float64)
    v = np.zeros(w.shape)
    v[used] = vals[np.asarray(inv).reshape(-1)]
    return (v * w).sum(axis=1), len(nodes)
