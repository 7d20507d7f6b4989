"""The band of `pg_adaptive.refine` (issue 18, docs/dev-notes/issue-18-pg-21.md): P_g needed at
cell resolution only in a band (the measured and mirrored surface and the prior's completion
samples, grown by a ball), the hierarchy of lattices evaluated and refined only where its blocks
meet it.

- The first lattice: the flow at the corners of the blocks that meet the band, and at every 2nd
  node an axis (and the last), whose cubic across gives the other nodes (`band_lattice`): the
  blocks outside the band get a coarser P_g, and a band block's cubic reads its outer stencil
  nodes from it (its probe measures what that costs).
- The first lattice's probes only in the blocks that meet the band (at the block's centre, as
  for the whole box: a cubic misses most there; a probe at the band's cell the nearest the
  centre measured less and let a band error of 0.015 through on the pf_small flow).
- On the finer lattices only the sub-blocks that meet the band, their nodes from their own
  corners, and a sub-block's estimate over its band cells only (`gather`).
- Optionally after all that (`refine(check=...)`, issue-18-pg-22.md), the a-posteriori check
  `verify`: the flow at one band cell a block, the block's band cells evaluated where it misses."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np


def gather(mask: np.ndarray, blocks: np.ndarray, st) -> np.ndarray:
    """(B, s0, s1, s2) bool: `mask` at the cells of `blocks` (B, 3) of `st` cells (False past
    its end)."""
    c = [blocks[:, a][:, None] * st[a] + np.arange(st[a])[None, :] for a in range(3)]
    ci = np.broadcast_arrays(c[0][:, :, None, None], c[1][:, None, :, None], c[2][:, None, None, :])
    inside = (ci[0] < mask.shape[0]) & (ci[1] < mask.shape[1]) & (ci[2] < mask.shape[2])
    out = np.zeros(inside.shape, bool)
    out[inside] = mask[tuple(x[inside] for x in ci)]
    return out


def weights_at(t: np.ndarray, pos: np.ndarray) -> np.ndarray:
    """(len(t), len(pos)): Lagrange weights at t from the 4 nearest of the sorted node positions
    `pos` (not evenly spaced; one-sided at the ends)."""
    t, pos = np.asarray(t, np.float64), np.asarray(pos, np.float64)
    k = min(4, len(pos))
    base = np.clip(np.searchsorted(pos, t, side="right") - 1 - (k - 1) // 2, 0, len(pos) - k)
    w, rows = np.zeros((len(t), len(pos))), np.arange(len(t))
    for a in range(k):
        wa = np.ones(len(t))
        for b in range(k):
            if b != a:
                wa *= (t - pos[base + b]) / (pos[base + a] - pos[base + b])
        w[rows, base + a] += wa
    return w


def band_lattice(get: Callable[[np.ndarray], np.ndarray], m, st, inb: np.ndarray) -> np.ndarray:
    """(m) the first lattice's values (the module's text): the flow at the corners of the blocks
    `inb` (bool, blocks an axis) and at every 2nd node an axis and the last, the cubic of the
    latter at the other nodes. `get(cell coordinates (M, 3)) -> values (M,)`."""
    need = np.zeros(m, bool)
    b = np.argwhere(inb)
    for d in np.ndindex(2, 2, 2):
        need[b[:, 0] + d[0], b[:, 1] + d[1], b[:, 2] + d[2]] = True
    pos = [np.unique(np.r_[np.arange(0, v, 2), v - 1]) for v in m]
    sub = np.stack(np.meshgrid(*pos, indexing="ij"), -1).reshape(-1, 3)
    vals = get(sub * np.asarray(st)).reshape([len(p) for p in pos])
    w = [weights_at(np.arange(v), p) for v, p in zip(m, pos, strict=True)]
    lat = np.einsum("ia,jb,kc,abc->ijk", w[0], w[1], w[2], vals, optimize=True)
    idx = np.argwhere(need)
    lat[tuple(idx.T)] = get(idx * np.asarray(st))
    return lat


def verify(nodes, cur: np.ndarray, band: np.ndarray, to_p, *, levels, tol: float) -> dict:
    """The a-posteriori check (docs/dev-notes/issue-18-pg-22.md), after the hierarchy: the flow
    at one band cell not yet evaluated of every block of `levels[0]` cells that meets `band`,
    the one where a cubic on the block's corners misses most (the largest sum over the axes of
    u (1 - u) (1 + u) (2 - u), u the cell's place in the block), against `cur` (the padded
    log-density, updated in place); in a block whose miss there exceeds `tol` (P_g) the same
    check of its sub-blocks of `levels[1]` cells, and so on; a block of the last level that
    misses gets the flow at every one of its band cells. Each stride must divide the one
    before. `nodes` holds and counts the evaluations (`pg_adaptive._Nodes`)."""
    shape = band.shape
    box = tuple(slice(k) for k in shape)
    blocks, prev = None, None
    checks, failed = 0, []
    for st in (np.asarray(v) for v in levels):
        if blocks is None:
            nb = tuple(-(-k // s) for k, s in zip(shape, st, strict=True))
            blocks = np.argwhere(np.ones(nb, bool))
        else:
            r = prev // st
            sub = np.stack(np.meshgrid(*[np.arange(v) for v in r], indexing="ij"), -1)
            blocks = (blocks[:, None, :] * r + sub.reshape(1, -1, 3)).reshape(-1, 3)
        live = gather(band & np.isnan(nodes.val[box]), blocks, st).reshape(len(blocks), -1)
        blocks, live = blocks[live.any(axis=1)], live[live.any(axis=1)]
        offs = np.stack(np.meshgrid(*[np.arange(s) for s in st], indexing="ij"), -1).reshape(-1, 3)
        u = offs / st
        score = (u * (1.0 - u) * (1.0 + u) * (2.0 - u)).sum(axis=1) - 1e-6 * np.arange(len(offs))
        c = blocks * st + offs[np.argmax(np.where(live, score[None, :], -np.inf), axis=1)]
        before = to_p(cur[tuple(c.T)])
        cur[tuple(c.T)] = nodes.get(c)
        blocks = blocks[np.abs(before - to_p(cur[tuple(c.T)])) > tol]
        checks += len(c)
        failed.append(len(blocks))
        prev = st
    assert blocks is not None and prev is not None
    fix = np.argwhere(gather(band, blocks, prev))
    c = blocks[fix[:, 0]] * prev + fix[:, 1:]
    cur[tuple(c.T)] = nodes.get(c)
    return dict(checks=checks, check_failed=failed)
