"""Two parallel ridges (a twin-boom aircraft): the plane of symmetry between them.

On a one-sided view the plane of symmetry is put at the ridge, where the target stands highest
across the heading (`unseen.ridge_y`: the fuselage's top). A twin-boom aircraft (the suite's
c337-port-far-high) has two ridges, its booms, with the pod between them; the ridge then lies on
one boom, 1.35 m off the plane, and the prior, scoring that box, prefers the wing's axis.

Method: the highest points across the heading, strip by strip along it (the ridge's strips:
each strip's points above its `unseen.RIDGE_TOP` height percentile), binned across the heading
(`BIN` m; every strip weighs the same); for each candidate plane (from the seen far edge to
`EXT` x the seen width beyond the seen middle, steps of `STEP`) the histogram's overlap with its
own mirror image (the sum of the smaller of the two, where the image lies in the seen range):
the booms map onto each other and the pod onto itself about the true plane. The candidate
with the largest overlap is taken only when it lies more than `MIN_MOVE` from the ridge: on the
suite's single-fuselage aircraft the two stand within 0.2 m of each other (the ridge is kept
there), on c337 0.6 m apart.
"""

from __future__ import annotations

import numpy as np

BIN = 0.25  # m, the highest points' histogram across the heading
STEP = 0.05  # m between candidate planes
EXT = 0.1  # candidates reach this share of the seen width beyond the seen middle
MIN_MOVE = 0.5  # m: the symmetric plane replaces the ridge only when this far from it
STRIPS = 24
STRIP_MIN = 20  # points a strip needs


def top_histogram(local, top: float, lo: float, hi: float):
    """(bin centres, weights): each strip's (along x) points above its `top` height percentile,
    binned in y over [lo, hi], each strip's share summing to 1."""
    x, h = local[:, 0], local[:, 2]
    edges = np.linspace(float(x.min()), float(x.max()), STRIPS + 1)
    strip = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, STRIPS - 1)
    y_edges = np.arange(lo - BIN, hi + BIN, BIN)
    hist = np.zeros(len(y_edges) - 1)
    for k in range(STRIPS):
        m = strip == k
        if m.sum() < STRIP_MIN:
            continue
        y_top = local[m][h[m] >= np.percentile(h[m], top), 1]
        counts, _ = np.histogram(y_top, y_edges)
        hist += counts / max(len(y_top), 1)
    return 0.5 * (y_edges[:-1] + y_edges[1:]), hist


def symmetric_top(local, far: float, top: float) -> float | None:
    """The local y about which the cluster's highest points (M, 3; x along the heading, z up)
    are most nearly mirror-symmetric, searched from the seen far edge `far` to beyond the seen
    middle (see the module docstring); None with too few points."""
    if len(local) < STRIP_MIN:
        return None
    lo, hi = (float(v) for v in np.percentile(local[:, 1], [0.5, 99.5]))
    mid = 0.5 * (lo + hi)
    yc, hist = top_histogram(local, top, lo, hi)
    if not hist.any():
        return None
    beyond = mid + EXT * (hi - lo) * float(np.sign(mid - far))
    a, b = sorted((far, beyond))
    cands = np.arange(a, b + 1e-9, STEP)
    best, best_y = -1.0, None
    for p in cands:
        image = 2.0 * p - yc
        seen = (image >= lo) & (image <= hi)
        overlap = float(np.minimum(hist, np.interp(image, yc, hist))[seen].sum())
        if overlap > best + 1e-12:
            best, best_y = overlap, float(p)
    return best_y


def between_ridges(local, far: float, ridge: float, top: float) -> float:
    """The plane: the symmetric top's (`symmetric_top`) when more than `MIN_MOVE` from the
    `ridge`, else the ridge."""
    y = symmetric_top(local, far, top)
    return y if y is not None and abs(y - ridge) > MIN_MOVE else ridge
