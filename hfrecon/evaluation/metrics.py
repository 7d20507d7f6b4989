"""Distances to the truth and the scores built on them: occupancy (ROC-AUC, best F1 over the
cells of the target box against the true surface band) and surface (accuracy, completeness,
F-score, Chamfer of a predicted mesh, split into the seen and unseen parts of the truth)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from hfrecon.meshes import sample_surface as _sample_faces
from hfrecon.truth import Truth
from hfrecon.types import GridSpec, Mesh

if TYPE_CHECKING:
    from hfrecon.meshing import Mesher

THRESHOLD_CELLS = 3.0  # headline F-score distance, in cells (see the package docstring)
FSCORE_AT_M = (0.1, 0.2, 0.3, 0.5)  # extra overall F-score thresholds reported, m
BAND_CELLS = 1.0  # true surface band half-width, in cells
LEVEL = 0.5  # iso level when the run's config names none; values equal to it count as free
UNKNOWN_EPS = 1e-6  # |P - 0.5| below this is "unknown"
SAMPLE_CAP = 400_000  # most points sampled on one predicted mesh
SAMPLE_MIN = 1000


class MeshDistance:
    """Exact unsigned point-to-triangle-mesh distance (open3d's BVH); empty mesh -> +inf."""

    def __init__(self, mesh: Mesh):
        self._scene = None
        if len(mesh.faces) == 0:
            return
        import open3d as o3d

        self._o3d = o3d
        self._scene = o3d.t.geometry.RaycastingScene()
        self._scene.add_triangles(
            o3d.core.Tensor(np.ascontiguousarray(mesh.vertices, np.float32)),
            o3d.core.Tensor(np.ascontiguousarray(mesh.faces, np.uint32)),
        )

    def __call__(self, points: np.ndarray) -> np.ndarray:
        """(N, 3) points -> (N,) float64 distances."""
        if self._scene is None:
            return np.full(len(points), np.inf)
        q = self._o3d.core.Tensor(np.ascontiguousarray(points, np.float32))
        return self._scene.compute_distance(q).numpy().astype(np.float64)


def surface_band(
    truth: Truth, spec: GridSpec, mask: np.ndarray, band_cells: float = BAND_CELLS
) -> tuple[np.ndarray, np.ndarray]:
    """(occupied, ignored) cell masks over the grid: true target band, and seabed-only band."""
    band = band_cells * spec.resolution
    centres = spec.centres()
    occ = mask.ravel() & near_box(centres, truth.target.vertices, band)
    occ[occ] = MeshDistance(truth.target)(centres[occ]) <= band
    ign = mask.ravel() & ~occ & near_box(centres, truth.seabed.vertices, band)
    ign[ign] = MeshDistance(truth.seabed)(centres[ign]) <= band
    return occ.reshape(mask.shape), ign.reshape(mask.shape)


def near_box(points: np.ndarray, vertices: np.ndarray, pad: float) -> np.ndarray:
    """Points inside the vertices' bounding box grown by `pad` (a cheap distance pre-filter)."""
    if len(vertices) == 0:
        return np.zeros(len(points), bool)
    lo, hi = vertices.min(axis=0) - pad, vertices.max(axis=0) + pad
    return np.all((points >= lo) & (points <= hi), axis=1)


def occupancy_scores(scores: np.ndarray, labels: np.ndarray) -> dict[str, Any]:
    """ROC-AUC, best F1 (and its threshold), F1 at LEVEL, and a thinned ROC curve."""
    from sklearn.metrics import precision_recall_curve, roc_auc_score, roc_curve

    labels = np.asarray(labels, bool)
    scores = np.asarray(scores, np.float64)
    out: dict[str, Any] = {"positives": int(labels.sum()), "cells": int(labels.size)}
    if labels.all() or not labels.any():
        return out | {"roc_auc": None, "best_f1": None, "best_f1_threshold": None,
                      "f1_at_level": None, "roc": None}  # fmt: skip
    out["roc_auc"] = float(roc_auc_score(labels, scores))
    prec, rec, thr = precision_recall_curve(labels, scores)
    f1 = np.where(prec + rec > 0, 2 * prec * rec / np.maximum(prec + rec, 1e-300), 0.0)[:-1]
    best = int(np.argmax(f1))
    out["best_f1"] = float(f1[best])
    out["best_f1_threshold"] = float(thr[best])
    pred = scores > LEVEL
    tp = int((pred & labels).sum())
    out["f1_at_level"] = float(2 * tp / max(int(pred.sum()) + int(labels.sum()), 1))
    fpr, tpr, _ = roc_curve(labels, scores, drop_intermediate=True)
    keep = np.unique(np.linspace(0, len(fpr) - 1, min(len(fpr), 256)).astype(int))
    out["roc"] = (fpr[keep], tpr[keep])
    return out


def extract_surface(
    grid: np.ndarray, spec: GridSpec, mask: np.ndarray, level: float, mesher: Mesher
) -> Mesh:
    """The target's mesh of `grid` as `process` writes it (`Mesher.target`: marching cubes just
    above `level` between cells of `mask`, small components dropped), world coordinates.
    `mesher` is the run's (`Mesher.from_config` of its `meshing` section)."""
    from dataclasses import replace

    mesher = replace(mesher, level=float(level))
    return mesher.target(grid, spec, np.asarray(mask, bool))


def raw_surface(grid: np.ndarray, spec: GridSpec, mask: np.ndarray, level: float = LEVEL) -> Mesh:
    """The uncleaned marching-cubes surface of `grid` between cells of `mask` (no component is
    dropped): scored beside the written mesh, because cleaning penalises fragmented maps."""
    from hfrecon.meshing import marching_cubes

    return marching_cubes(grid, spec, float(level), np.asarray(mask, bool))


def sample_surface(mesh: Mesh, spacing: float, seed: int = 0, cap: int = SAMPLE_CAP) -> np.ndarray:
    """Points uniformly by area on a mesh, about one per spacing^2 (deterministic)."""
    if len(mesh.faces) == 0:
        return np.zeros((0, 3))
    tri = mesh.vertices[mesh.faces]
    total = 0.5 * float(np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]),
                                       axis=1).sum())  # fmt: skip
    if total <= 0:
        return mesh.vertices.copy()
    n = int(np.clip(math.ceil(total / spacing**2), SAMPLE_MIN, cap))
    return _sample_faces(mesh, n, np.random.default_rng(seed))[0]


def _prf(acc_d: np.ndarray, comp_d: np.ndarray, tau: float) -> dict[str, Any]:
    """Precision/recall/F-score at tau and Chamfer parts from the two distance sets."""
    precision = float((acc_d <= tau).mean()) if len(acc_d) else None
    recall = float((comp_d <= tau).mean()) if len(comp_d) else None
    if precision is None or recall is None or precision + recall == 0:
        fscore = 0.0 if recall is not None else None
    else:
        fscore = 2 * precision * recall / (precision + recall)
    accuracy = float(acc_d.mean()) if len(acc_d) else None
    finite = comp_d[np.isfinite(comp_d)]
    completeness = float(comp_d.mean()) if len(comp_d) and len(finite) == len(comp_d) else None
    chamfer = None
    if accuracy is not None and completeness is not None:
        chamfer = 0.5 * (accuracy + completeness)
    return {
        "precision": precision,
        "recall": recall,
        "fscore": fscore,
        "accuracy_m": accuracy,
        "completeness_m": completeness,
        "chamfer_m": chamfer,
        "pred_points": int(len(acc_d)),
        "true_points": int(len(comp_d)),
    }


@dataclass
class TruthIndex:
    """Precomputed look-ups on the truth shared by every method."""

    truth: Truth
    target_dist: MeshDistance
    seabed_dist: MeshDistance
    tree: Any  # scipy KDTree over truth.surface_points

    @classmethod
    def build(cls, truth: Truth) -> TruthIndex:
        """Distance structures over the true target, seabed and surface samples."""
        from scipy.spatial import KDTree

        return cls(
            truth, MeshDistance(truth.target), MeshDistance(truth.seabed),
            KDTree(truth.surface_points),
        )  # fmt: skip

    def on_seabed(self, points: np.ndarray, d_target: np.ndarray, tau: float) -> np.ndarray:
        """Points nearer the seabed than the target and within `tau` of it."""
        if len(points) == 0 or len(self.truth.seabed.faces) == 0:
            return np.zeros(len(points), bool)
        d_seabed = self.seabed_dist(points)
        return (d_seabed <= tau) & (d_seabed < d_target)


def surface_metrics(mesh: Mesh, index: TruthIndex, tau: float, spacing: float) -> dict[str, Any]:
    """Accuracy / completeness / F-score of a predicted mesh, overall and per seen/unseen part."""
    truth = index.truth
    pred = sample_surface(mesh, spacing)
    acc_d = index.target_dist(pred)
    drop = index.on_seabed(pred, acc_d, tau)
    pred, acc_d = pred[~drop], acc_d[~drop]
    comp_d = MeshDistance(mesh)(truth.surface_points)
    if len(pred):
        _, nearest = index.tree.query(pred)
        pred_seen = truth.seen[nearest]
    else:
        pred_seen = np.zeros(0, bool)
    out = _prf(acc_d, comp_d, tau)
    out["fscore_at"] = {f"{t:g}": _prf(acc_d, comp_d, t)["fscore"] for t in FSCORE_AT_M}
    out["seen"] = _prf(acc_d[pred_seen], comp_d[truth.seen], tau)
    out["unseen"] = _prf(acc_d[~pred_seen], comp_d[~truth.seen], tau)
    out["mesh_faces"] = int(len(mesh.faces))
    return out
