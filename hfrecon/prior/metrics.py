"""Completion metrics: Chamfer distance, precision / recall / F-score at a distance threshold,
and a Gaussian kernel density estimate as the likelihood baseline."""

from __future__ import annotations

import numpy as np
from scipy.spatial import KDTree


def nn_dist(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(len(a),) distance from each point of a (N, 3) to its nearest point of b (M, 3)."""
    return KDTree(b).query(a, k=1)[0]


def chamfer(pred: np.ndarray, truth: np.ndarray) -> float:
    """Symmetric Chamfer distance: mean nn distance pred->truth plus truth->pred (not squared)."""
    return float(nn_dist(pred, truth).mean() + nn_dist(truth, pred).mean())


def bbox_diagonal(points: np.ndarray) -> float:
    """Length of the diagonal of the axis-aligned bounding box of (N, 3)."""
    return float(np.linalg.norm(points.max(0) - points.min(0)))


def fscore(pred: np.ndarray, truth: np.ndarray, threshold: float) -> dict[str, float]:
    """precision (share of pred within `threshold` of truth), recall (share of truth within
    `threshold` of pred) and their harmonic mean F (0 when both are 0)."""
    p = float((nn_dist(pred, truth) <= threshold).mean())
    r = float((nn_dist(truth, pred) <= threshold).mean())
    f = 0.0 if p + r == 0 else 2 * p * r / (p + r)
    return {"precision": p, "recall": r, "f": f}


def completion_scores(
    pred: np.ndarray, truth: np.ndarray, fractions=(0.01, 0.02)
) -> dict[str, float]:
    """Chamfer and F/precision/recall at thresholds given as shares of truth's bbox diagonal."""
    out = {"chamfer": chamfer(pred, truth)}
    diag = bbox_diagonal(truth)
    for frac in fractions:
        for k, v in fscore(pred, truth, frac * diag).items():
            out[f"{k}@{frac:g}"] = v
    return out


def kde_log_density(centres: np.ndarray, queries: np.ndarray, bandwidth: float) -> np.ndarray:
    """(M,) log-density at queries (M, 3) of an isotropic Gaussian KDE on centres (N, 3)."""
    from scipy.special import logsumexp

    h2 = bandwidth**2
    out = np.empty(len(queries))
    for s in range(0, len(queries), 1024):  # chunks bound the (chunk, N) distance matrix
        q = queries[s : s + 1024]
        d2 = ((q[:, None, :] - centres[None, :, :]) ** 2).sum(-1)
        out[s : s + 1024] = logsumexp(-0.5 * d2 / h2, axis=1)
    return out - np.log(len(centres)) - 1.5 * np.log(2 * np.pi * h2)


def choose_bandwidth(pairs, candidates) -> tuple[float, dict[float, float]]:
    """The KDE bandwidth of `candidates` with the best mean log-likelihood over
    `pairs` = [(centres, queries), ...]; also returns candidate -> mean log-likelihood."""
    scores = {
        float(h): float(np.mean([kde_log_density(c, q, h).mean() for c, q in pairs]))
        for h in candidates
    }
    return max(scores, key=lambda h: scores[h]), scores
