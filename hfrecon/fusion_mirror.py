"""The mirror expert's weights on the never-seen side (`fusion.mirror_weight_unseen*`): the
per-cell sharpening `unseen_mirror`, its local form `local_unseen_mirror`
(`fusion.mirror_weight_reach`) and the hit sheet (`fusion.mirror_nohit_sheet`, issue 17,
hmfloor-20): which cells without a (mirrored) hit lie on the sheet the mirrored hits make.

Where the gate leaves the prior out the never-seen side's mirror is sharpened only in the cells
with a (mirrored) hit (`fusion.mirror_weight_unseen_nohit_unexplained`): a noisy dive's
reflected Hilbert shell is fatter than its mirrored hits and, sharpened, draws the ridge off
them. On a flat face with sparse mirrored hits the same rule leaves holes in the sheet between
the hits (barges' surface F -0.03). `hit_sheet` measures the hits' local spread: in a Gaussian
window the hit cells' (weighted by P_c) second moments give a local plane (the centroid and the
normal of the least spread) and the spread across it. A cell without a hit is on the sheet when
it touches a hit cell, lies within `offset` cells of that plane, and the spread across the plane
is below `thick` cells: a hole in a thin sheet, not the halo beside a thick one."""

from __future__ import annotations

import numpy as np

from hfrecon.types import mask_box

_EPS = 1e-12
_UNKNOWN_TOL = 1e-6  # the Hilbert map is exactly 0.5 (UNKNOWN) where no ray came near
SHEET_SIGMA = 1.5  # the window of the hits' moments, cells
SHEET_OFFSET = 1.0  # a cell on the sheet lies within this of the hits' local plane, cells
SHEET_THICK = 1.0  # and the hits' spread across that plane (its standard deviation) is below this


def unseen_cells(experts: dict[str, np.ndarray]) -> np.ndarray:
    """Where the Hilbert map is unknown (the never-seen side) and the mirror calls the cell
    occupied (P_m > 0.5): the cells `unseen_mirror` sharpens."""
    m = np.asarray(experts["mirror"])
    return (np.abs(np.asarray(experts["hilbert"], np.float64) - 0.5) <= _UNKNOWN_TOL) & (m > 0.5)


def sharpened(p: np.ndarray, w) -> np.ndarray:
    """sigmoid(w logit p), p clipped to (1e-12, 1 - 1e-12); float64."""
    p = np.clip(np.asarray(p, np.float64), _EPS, 1.0 - _EPS)
    return 1.0 / (1.0 + np.exp(-w * np.log(p / (1.0 - p))))


def unseen_mirror(
    experts: dict[str, np.ndarray], weight: float, nohit: float | None = None
) -> dict[str, np.ndarray]:
    """The mirror expert's log-odds scaled by `weight` where the Hilbert map is unknown (the
    never-seen side) and the mirror calls the cell occupied (P_m > 0.5): the only measured
    evidence there, and as diffuse as the fat shell it copies (docs/fusion.md); by `nohit`
    instead where the count expert has no (mirrored) hit (P_c = 0; None: `weight`). Free claims,
    weight 1 or no Hilbert map/mirror: the experts as they are (the same arrays)."""
    nohit = None if nohit is None or "counts" not in experts else float(nohit)
    if "mirror" not in experts or "hilbert" not in experts or weight == 1.0 == (nohit or 1.0):
        return experts
    m = np.asarray(experts["mirror"])
    sel = unseen_cells(experts)  # the clip in `sharpened` keeps which side of 0.5 a value is
    w = float(weight) if nohit is None else np.where(experts["counts"][sel] > 0, weight, nohit)
    out = dict(experts, mirror=m.astype(np.float32))  # a copy of the mirror grid
    out["mirror"][sel] = sharpened(m[sel], w)
    return out


def local_unseen_mirror(
    grids: dict[str, np.ndarray], mask: np.ndarray, weight: float, reach: int
) -> np.ndarray:
    """The mirror grid with `unseen_mirror`'s weight only where, in the reach^3 cells around,
    the mirror image is known (P_m not 0.5) in more cells than the Hilbert map is (the target's
    never-seen side, not the seen side's shadow; docs/fusion.md). Outside `mask`: as it is."""
    from scipy.ndimage import uniform_filter

    m = np.asarray(grids["mirror"], np.float32)
    box = mask_box(mask, int(reach))
    if box is None or weight == 1.0:
        return m
    h = np.asarray(grids["hilbert"][box], np.float64)
    seen = uniform_filter((np.abs(h - 0.5) > _UNKNOWN_TOL).astype(np.float32), int(reach))
    known = uniform_filter((np.abs(m[box] - 0.5) > _UNKNOWN_TOL).astype(np.float32), int(reach))
    sharp = unseen_mirror({"hilbert": h, "mirror": m[box]}, weight)["mirror"]
    out = m.copy()
    out[box] = np.where((known > seen) & np.asarray(mask[box], bool), sharp, m[box])
    return out


def _moments(
    w: np.ndarray, sigma: float, origin: tuple[int, ...] = (0, 0, 0)
) -> tuple[np.ndarray, list[np.ndarray], np.ndarray]:
    """(window weight, centroid per axis, 3x3 covariance) of the weights `w` in a Gaussian
    window of `sigma` cells around every cell, in index coordinates (`w`'s first cell at
    `origin`)."""
    from scipy.ndimage import gaussian_filter

    axes = np.meshgrid(*[np.arange(n, dtype=np.float64) + o for n, o in zip(w.shape, origin,
                                                                            strict=True)],
                       indexing="ij")  # fmt: skip
    s0 = gaussian_filter(w, sigma)
    safe = np.where(s0 > 0, s0, 1.0)
    mu = [gaussian_filter(w * a, sigma) / safe for a in axes]
    cov = np.empty(w.shape + (3, 3))
    for i in range(3):
        for j in range(i, 3):
            v = gaussian_filter(w * axes[i] * axes[j], sigma) / safe - mu[i] * mu[j]
            cov[..., i, j] = cov[..., j, i] = v
    return s0, mu, cov


def hit_sheet(
    grids: dict[str, np.ndarray],
    mask: np.ndarray,
    *,
    sigma: float = SHEET_SIGMA,
    offset: float = SHEET_OFFSET,
    thick: float = SHEET_THICK,
    unseen_only: bool = True,
) -> np.ndarray:
    """Bool grid: the never-seen side's cells (`unseen_cells`) inside `mask` without a (mirrored)
    hit that lie on the mirrored hits' sheet (see the module docstring): a 26-neighbour of a hit
    cell, within `offset` cells of the plane of the hits' moments in a `sigma`-cell window, whose
    spread across it is below `thick` cells (`unseen_only` false: every side's cells without a
    hit, `fusion.count_floor_sheet`). No counts, mirror or Hilbert map: none."""
    from scipy.ndimage import binary_dilation

    out = np.zeros(np.shape(grids["hilbert"]), bool)
    if not all(k in grids for k in ("counts", "mirror", "hilbert")):
        return out
    mask = np.asarray(mask, bool)
    hit = (np.asarray(grids["counts"]) > 0) & mask
    pad = int(4.0 * sigma + 0.5) + 2  # gaussian_filter's reach (truncate 4) and the neighbour
    box = mask_box(hit, pad)
    if box is None:
        return out
    hb = hit[box]
    cand = mask[box] & ~hb
    if unseen_only:
        cand &= unseen_cells({k: grids[k][box] for k in ("hilbert", "mirror")})
    cand &= np.asarray(binary_dilation(hb, np.ones((3, 3, 3), bool)), bool)
    if not cand.any():
        return out
    w = np.where(hb, np.asarray(grids["counts"][box], np.float64), 0.0)
    # the moments on the candidates' box and the filter's reach (truncate 4) only: at the
    # candidates every value the three passes read lies inside it, so the same bits as on `box`
    near = mask_box(cand, int(4.0 * float(sigma) + 0.5))
    assert near is not None
    cand = cand[near]
    s0, mu, cov = _moments(w[near], float(sigma), tuple(int(q.start) for q in near))
    cand &= s0 > 0
    ev, vec = np.linalg.eigh(cov[cand])  # ascending: column 0 the normal of the least spread
    ijk = np.argwhere(cand).astype(np.float64) + [q.start for q in near]
    centre = np.stack([m[cand] for m in mu], axis=1)
    across = np.abs(np.einsum("ij,ij->i", ijk - centre, vec[:, :, 0]))
    on = (across <= offset) & (np.sqrt(np.maximum(ev[:, 0], 0.0)) < thick)
    sub = np.zeros(cand.shape, bool)
    sub[cand] = on
    whole = np.zeros(hb.shape, bool)
    whole[near] = sub
    out[box] = whole
    return out


def sheet_mirror(grids: dict[str, np.ndarray], mask: np.ndarray, factor: float) -> np.ndarray:
    """The mirror grid with its log-odds times `factor` in the `hit_sheet` cells (float32): a
    rule that weighs the cells without a hit by w_nohit then weighs these by factor * w_nohit,
    the hit cells' weight. Factor 1 or no sheet: the grid as it is."""
    m = np.asarray(grids["mirror"])
    if factor == 1.0:
        return m
    sheet = hit_sheet(grids, mask)
    if not sheet.any():
        return m
    out = np.array(m, np.float32)
    out[sheet] = sharpened(m[sheet], float(factor))
    return out


def unseen_unpassed(free: np.ndarray, hilbert: np.ndarray) -> np.ndarray:
    """The pass tally's e (`counts.PassTally.free`) with no passes (e = 1) where the Hilbert map
    is unknown (the never-seen side): its passes there are the seen side's, mirrored, and on a far
    noisy pass they cross the true surface (`fusion.free_pass_unseen_unexplained`, floor-21)."""
    unknown = np.abs(np.asarray(hilbert, np.float64) - 0.5) <= _UNKNOWN_TOL
    return np.where(unknown, np.float32(1.0), np.asarray(free, np.float32)).astype(np.float32)
