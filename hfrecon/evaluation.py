"""Quantitative evaluation of a run against the simulator's ground truth (DESIGN.md, Evaluation).

What is measured, for every grid of a run (Hilbert-only, prior-only, fused, mirror, OctoMap):

- Occupancy: ROC-AUC and best F1 over the cells of the target box. A cell is *occupied* when its
  centre lies within `band_cells` cells (default 1) of the true target surface (exact
  point-to-mesh distance), *free* otherwise; cells near the seabed but not near the target are
  left out (they are truly occupied, but not by the target, and no expert is asked about them).
- Surface: the marching-cubes surface of the grid at `level` (the run's `meshing.level`, so the
  mesh scored is the mesh the pipeline makes; unknown = 0.5 is *not* occupied: the iso level is
  taken just above it) inside the target box, sampled uniformly by area.
  Accuracy = distance of predicted points to the true mesh; completeness = distance of the true
  surface samples to the predicted mesh. Precision / recall are the shares within `threshold_m`
  (default THRESHOLD_CELLS = 3 cells, 0.3 m at 0.1 m: the sample logs' sonar spreads a surface
  over +-0.2-0.3 m, 1 deg elevation noise at 10-15 m range plus 0.2-0.35 m navigation drift, so
  0.1 m would score noise, not method), F-score their harmonic mean, Chamfer the mean of the two
  mean distances; the overall F-score is also given at FSCORE_AT_M (0.1, 0.2, 0.3, 0.5 m).
  Each is split into the seen and unseen parts of the true surface (truth `seen` flags; a
  predicted point belongs to the part of its nearest true surface sample). Predicted
  points on the seabed (nearer the seabed than the target, and within the threshold of it) are
  left out.
- Occluded false positives: the *observed* cells are those a logged sensor ray crossed on its way
  to its hit, plus the cells within one cell of a hit (ray casting the run's own frames, logged
  poses, same range limits); the *occluded region* is every other cell of the target box. A false
  positive there is a cell above `level` that is not in the true surface band. Without the log,
  the observed cells fall back to "Hilbert map not 0.5" (the report says which was used).
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hfrecon.errors import InputError
from hfrecon.types import Frame, GridSpec, Mesh

REPORT_FORMAT = "hfrecon-eval/1"
THRESHOLD_CELLS = 3.0  # headline F-score distance, in cells (see the module docstring)
FSCORE_AT_M = (0.1, 0.2, 0.3, 0.5)  # extra overall F-score thresholds reported, m
BAND_CELLS = 1.0  # true surface band half-width, in cells
LEVEL = 0.5  # iso level when the run's config names none; values equal to it count as free
UNKNOWN_EPS = 1e-6  # |P - 0.5| below this is "unknown" in the Hilbert-map fallback
METHOD_ORDER = ("hilbert", "prior", "mirror", "fused", "octomap")
METHOD_LABELS = {
    "hilbert": "Hilbert-only",
    "prior": "prior-only",
    "mirror": "mirror-only",
    "fused": "fused",
    "octomap": "OctoMap",
}


@dataclass(frozen=True)
class Truth:
    """The simulator's ground truth (`<stem>.truth.npz`, contract in COMMON.md), world frame."""

    target: Mesh
    seabed: Mesh
    surface_points: np.ndarray  # (M, 3)
    seen: np.ndarray  # (M,) bool
    T_world_target: np.ndarray  # (4, 4)
    target_size: np.ndarray  # (3,)

    @classmethod
    def load(cls, path: Path) -> Truth:
        """Read a truth file; a missing file or key is a one-line InputError."""
        data = _load_npz(path, "truth")
        need = ("target_vertices", "target_faces", "surface_points", "seen")
        missing = [k for k in need if k not in data]
        if missing:
            raise InputError(f"{path}: not a truth file (missing {', '.join(missing)})")
        seabed = Mesh(
            np.asarray(data.get("seabed_vertices", np.zeros((0, 3))), float).reshape(-1, 3),
            np.asarray(data.get("seabed_faces", np.zeros((0, 3))), np.int64).reshape(-1, 3),
        )
        pts = np.asarray(data["surface_points"], float).reshape(-1, 3)
        seen = np.asarray(data["seen"], bool).reshape(-1)
        if len(seen) != len(pts) or len(pts) == 0:
            raise InputError(f"{path}: surface_points and seen must be non-empty and match")
        return cls(
            target=Mesh(
                np.asarray(data["target_vertices"], float), np.asarray(data["target_faces"], int)
            ),
            seabed=seabed,
            surface_points=pts,
            seen=seen,
            T_world_target=np.asarray(data.get("T_world_target", np.eye(4)), float),
            target_size=np.asarray(data.get("target_size", np.zeros(3)), float),
        )


@dataclass
class RunGrids:
    """The grids of one run folder (`<stem>.fused.npz` + `<stem>.summary.json`)."""

    run_dir: Path
    stem: str
    spec: GridSpec
    grids: dict[str, np.ndarray]  # name -> (nx, ny, nz) float32 in [0, 1]
    target_mask: np.ndarray  # (nx, ny, nz) bool
    summary: dict[str, Any] = field(default_factory=dict)

    @property
    def log_path(self) -> Path | None:
        """The input log named in summary.json, when it names one."""
        log = self.summary.get("input", {}).get("log")
        return Path(log) if log else None


def _load_npz(path: Path, what: str) -> dict[str, np.ndarray]:
    try:
        with np.load(path, allow_pickle=False) as f:
            return {k: f[k] for k in f.files}
    except FileNotFoundError:
        raise InputError(f"{path}: no such {what} file") from None
    except (OSError, ValueError) as e:
        raise InputError(f"{path}: not a readable {what} .npz ({e})") from None


def find_stem(run_dir: Path) -> str:
    """The stem of the single `<stem>.fused.npz` in a run folder."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise InputError(f"{run_dir}: not a run folder (expected a folder from `hfrecon process`)")
    found = sorted(p.name[: -len(".fused.npz")] for p in run_dir.glob("*.fused.npz"))
    if not found:
        raise InputError(f"{run_dir}: no <stem>.fused.npz here; run `hfrecon process` first")
    if len(found) > 1:
        raise InputError(f"{run_dir}: several runs ({', '.join(found)}); keep one per folder")
    return found[0]


def load_run(run_dir: Path) -> RunGrids:
    """Read the grids and summary of a run folder."""
    run_dir = Path(run_dir)
    stem = find_stem(run_dir)
    data = _load_npz(run_dir / f"{stem}.fused.npz", "grid")
    for key in ("origin", "resolution", "shape", "target_mask"):
        if key not in data:
            raise InputError(f"{run_dir / (stem + '.fused.npz')}: missing key {key!r}")
    shape = tuple(int(s) for s in np.asarray(data["shape"]).reshape(3))
    spec = GridSpec(np.asarray(data["origin"], float).reshape(3), float(data["resolution"]), shape)
    grids = {
        k: np.asarray(data[k], np.float32)
        for k in METHOD_ORDER
        if k in data and np.shape(data[k]) == shape
    }
    summary: dict[str, Any] = {}
    summary_path = run_dir / f"{stem}.summary.json"
    if summary_path.exists():
        try:
            summary = json.loads(summary_path.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError) as e:
            raise InputError(f"{summary_path}: not valid JSON ({e})") from None
    mask = np.asarray(data["target_mask"], bool)
    return RunGrids(run_dir, stem, spec, grids, mask, summary)


def default_truth_path(run: RunGrids) -> Path:
    """`<log stem>.truth.npz` beside the log named in the run's summary.json."""
    log = run.log_path
    if log is None:
        raise InputError(f"{run.run_dir}: summary.json names no input log; pass --truth")
    return log.with_name(log.name.rsplit(".", 1)[0] + ".truth.npz")


# --- distances --------------------------------------------------------------------------------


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
    occ = mask.ravel() & _near_box(centres, truth.target.vertices, band)
    occ[occ] = MeshDistance(truth.target)(centres[occ]) <= band
    ign = mask.ravel() & ~occ & _near_box(centres, truth.seabed.vertices, band)
    ign[ign] = MeshDistance(truth.seabed)(centres[ign]) <= band
    return occ.reshape(mask.shape), ign.reshape(mask.shape)


def _near_box(points: np.ndarray, vertices: np.ndarray, pad: float) -> np.ndarray:
    """Points inside the vertices' bounding box grown by `pad` (a cheap distance pre-filter)."""
    if len(vertices) == 0:
        return np.zeros(len(points), bool)
    lo, hi = vertices.min(axis=0) - pad, vertices.max(axis=0) + pad
    return np.all((points >= lo) & (points <= hi), axis=1)


# --- occupancy ------------------------------------------------------------------------------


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


# --- surfaces ---------------------------------------------------------------------------------


def extract_surface(
    grid: np.ndarray, spec: GridSpec, mask: np.ndarray, level: float = LEVEL
) -> Mesh:
    """Marching-cubes surface of `grid` at `level` (just above, so 0.5 = unknown is outside),
    computed only inside `mask`, in world coordinates."""
    from skimage.measure import marching_cubes

    iso = level + UNKNOWN_EPS
    inside = grid > iso
    if not inside[mask].any() or inside[mask].all():
        return Mesh(np.zeros((0, 3)), np.zeros((0, 3), np.int64))
    # pad so surfaces reaching the grid border close instead of vanishing
    vol = np.pad(np.asarray(grid, np.float32), 1, constant_values=0.0)
    m = np.pad(mask, 1, constant_values=False)
    m = m | np.roll(m, 1, 0) | np.roll(m, 1, 1) | np.roll(m, 1, 2)  # cubes touching the mask
    try:
        verts, faces, _, _ = marching_cubes(vol, iso, mask=m, allow_degenerate=False)
    except (ValueError, RuntimeError):
        return Mesh(np.zeros((0, 3)), np.zeros((0, 3), np.int64))
    verts = spec.origin + (verts - 1.0) * spec.resolution
    return Mesh(verts.astype(np.float64), faces.astype(np.int64))


def sample_surface(mesh: Mesh, spacing: float, seed: int = 0, cap: int = 400_000) -> np.ndarray:
    """Points uniformly by area on a mesh, about one per spacing^2 (deterministic)."""
    if len(mesh.faces) == 0:
        return np.zeros((0, 3))
    tri = mesh.vertices[mesh.faces]  # (F, 3, 3)
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    total = float(area.sum())
    if total <= 0:
        return mesh.vertices.copy()
    n = int(np.clip(math.ceil(total / spacing**2), 1000, cap))
    rng = np.random.default_rng(seed)
    f = rng.choice(len(area), size=n, p=area / total)
    u, v = rng.random(n), rng.random(n)
    flip = u + v > 1
    u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
    t = tri[f]
    return t[:, 0] + u[:, None] * (t[:, 1] - t[:, 0]) + v[:, None] * (t[:, 2] - t[:, 0])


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
    tree: Any  # scipy cKDTree over truth.surface_points

    @classmethod
    def build(cls, truth: Truth) -> TruthIndex:
        """Distance structures over the true target, seabed and surface samples."""
        from scipy.spatial import cKDTree

        return cls(
            truth, MeshDistance(truth.target), MeshDistance(truth.seabed),
            cKDTree(truth.surface_points),
        )  # fmt: skip


def surface_metrics(mesh: Mesh, index: TruthIndex, tau: float, spacing: float) -> dict[str, Any]:
    """Accuracy / completeness / F-score of a predicted mesh, overall and per seen/unseen part."""
    truth = index.truth
    pred = sample_surface(mesh, spacing)
    acc_d = index.target_dist(pred)
    if len(pred) and len(truth.seabed.faces):
        d_seabed = index.seabed_dist(pred)
        on_seabed = (d_seabed <= tau) & (d_seabed < acc_d)
        pred, acc_d = pred[~on_seabed], acc_d[~on_seabed]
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


# --- observed / occluded ----------------------------------------------------------------------


def _trace_kernel():
    """The numba ray-marching kernel, compiled on first use (keeps import light)."""
    global _TRACE
    if _TRACE is None:
        import numba

        @numba.njit(cache=False)
        def trace(origin, hits, lower, res, shape, out):
            nx, ny, nz = shape[0], shape[1], shape[2]
            step = res / 3.0
            for r in range(hits.shape[0]):
                d = hits[r] - origin
                length = math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
                if length == 0.0:
                    continue
                # clip the segment to the grid box (slab method)
                t0, t1 = 0.0, 1.0
                for a in range(3):
                    hi = lower[a] + shape[a] * res
                    if abs(d[a]) < 1e-12:
                        if origin[a] < lower[a] or origin[a] > hi:
                            t1 = -1.0
                    else:
                        ta = (lower[a] - origin[a]) / d[a]
                        tb = (hi - origin[a]) / d[a]
                        t0 = max(t0, min(ta, tb))
                        t1 = min(t1, max(ta, tb))
                if t1 < t0:
                    continue
                n = int((t1 - t0) * length / step) + 1
                for s in range(n + 1):
                    t = min(t0 + s * step / length, t1)
                    i = int((origin[0] + t * d[0] - lower[0]) / res)
                    j = int((origin[1] + t * d[1] - lower[1]) / res)
                    k = int((origin[2] + t * d[2] - lower[2]) / res)
                    if 0 <= i < nx and 0 <= j < ny and 0 <= k < nz:
                        out[i, j, k] = True
            # the cells within one cell of each hit are observed (occupied) too
            for r in range(hits.shape[0]):
                i0 = int(math.floor((hits[r, 0] - lower[0]) / res))
                j0 = int(math.floor((hits[r, 1] - lower[1]) / res))
                k0 = int(math.floor((hits[r, 2] - lower[2]) / res))
                for i in range(i0 - 1, i0 + 2):
                    for j in range(j0 - 1, j0 + 2):
                        for k in range(k0 - 1, k0 + 2):
                            if 0 <= i < nx and 0 <= j < ny and 0 <= k < nz:
                                out[i, j, k] = True

        _TRACE = trace
    return _TRACE


_TRACE = None


def observed_mask(
    frames: Iterable[Frame],
    spec: GridSpec,
    *,
    min_range: float = 0.0,
    max_range: float = math.inf,
    max_frames: int | None = None,
) -> np.ndarray:
    """(nx, ny, nz) bool: cells some ray crossed up to its hit, or within one cell of a hit."""
    out = np.zeros(spec.shape, bool)
    trace = _trace_kernel()
    lower = np.asarray(spec.lower, np.float64)
    shape = np.asarray(spec.shape, np.int64)
    for n, frame in enumerate(frames):
        if max_frames is not None and n >= max_frames:
            break
        rng = np.linalg.norm(frame.points, axis=1)
        keep = (rng >= min_range) & (rng <= max_range)
        hits = np.ascontiguousarray(frame.points_world()[keep], np.float64)
        if len(hits):
            origin = np.ascontiguousarray(frame.origin_world, np.float64)
            trace(origin, hits, lower, float(spec.resolution), shape, out)
    return out


def occluded_false_positives(
    grid: np.ndarray, occluded: np.ndarray, occupied: np.ndarray, ignored: np.ndarray,
    resolution: float, level: float = LEVEL,
) -> dict[str, Any]:  # fmt: skip
    """False positives (> level, not in the true band) among the occluded cells."""
    negatives = occluded & ~occupied & ~ignored
    fp = negatives & (grid > level + UNKNOWN_EPS)
    n_neg = int(negatives.sum())
    return {
        "fp_cells": int(fp.sum()),
        "fp_rate": float(fp.sum() / n_neg) if n_neg else None,
        "fp_volume_m3": float(fp.sum() * resolution**3),
        "mean_p": float(grid[negatives].mean()) if n_neg else None,
        "occluded_free_cells": n_neg,
    }


def observed_from_hilbert(hilbert: np.ndarray) -> np.ndarray:
    """Fallback observed mask: cells where the Hilbert map is not exactly unknown (0.5)."""
    return np.abs(np.asarray(hilbert, np.float64) - 0.5) > UNKNOWN_EPS


# --- one run ----------------------------------------------------------------------------------


@dataclass
class Evaluation:
    """Everything one evaluation produced: the JSON-able report and what the plots need."""

    report: dict[str, Any]
    run: RunGrids
    truth: Truth
    occupied: np.ndarray  # (nx, ny, nz) bool true band
    occluded: np.ndarray  # (nx, ny, nz) bool
    roc: dict[str, tuple[np.ndarray, np.ndarray]]  # method -> (fpr, tpr)


def run_config(run: RunGrids):
    """The PipelineConfig the run used (from summary.json; defaults where it says nothing)."""
    from pydantic import ValidationError

    from hfrecon.config import PipelineConfig

    try:
        return PipelineConfig.model_validate(run.summary.get("config", {}))
    except ValidationError:
        return PipelineConfig()


def log_frames(log: Path, cfg) -> Iterable[Frame]:
    """The frames of a log as the pipeline reads them (H1's reader, the run's input config)."""
    from hfrecon.io.mcap_source import FrameSource

    return FrameSource.from_config(log, cfg.input)


def evaluate_grids(
    run: RunGrids,
    truth: Truth,
    *,
    observed: np.ndarray | None = None,
    threshold_m: float | None = None,
    level: float = LEVEL,
    band_cells: float = BAND_CELLS,
) -> Evaluation:
    """Score every grid of `run` against `truth`; `observed` None -> the Hilbert-map fallback."""
    spec, mask = run.spec, run.target_mask
    tau = float(threshold_m) if threshold_m else THRESHOLD_CELLS * spec.resolution
    occupied, ignored = surface_band(truth, spec, mask, band_cells)
    observed_from = "rays"
    if observed is None:
        if "hilbert" not in run.grids:
            raise InputError(
                f"{run.run_dir}: no log to ray-cast and no hilbert grid to fall back on"
            )
        observed, observed_from = observed_from_hilbert(run.grids["hilbert"]), "hilbert"
    occluded = mask & ~observed
    index = TruthIndex.build(truth)
    scored = mask & ~ignored
    methods: dict[str, Any] = {}
    roc: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for name in METHOD_ORDER:
        grid = run.grids.get(name)
        if grid is None:
            continue
        inside = grid[mask]
        if len(inside) and float(inside.max()) - float(inside.min()) < UNKNOWN_EPS:
            methods[name] = {"skipped": f"constant grid ({float(inside.min()):.3g})"}
            continue
        occ = occupancy_scores(grid[scored], occupied[scored])
        curve = occ.pop("roc")
        if curve is not None:
            roc[name] = curve
        mesh = extract_surface(grid, spec, mask, level)
        methods[name] = {
            "label": METHOD_LABELS[name],
            "occupancy": occ,
            "surface": surface_metrics(mesh, index, tau, spacing=spec.resolution),
            "occluded": occluded_false_positives(
                grid, occluded, occupied, ignored, spec.resolution, level
            ),
        }
    report = {
        "format": REPORT_FORMAT,
        "run": {"dir": str(run.run_dir), "stem": run.stem,
                "log": str(run.log_path) if run.log_path else None},
        "settings": {
            "threshold_m": tau, "level": level, "band_m": band_cells * spec.resolution,
            "resolution": spec.resolution, "observed_from": observed_from,
            "unknown_is_occupied": False,
        },
        "counts": {
            "target_cells": int(mask.sum()), "band_cells": int(occupied.sum()),
            "ignored_cells": int(ignored.sum()), "observed_cells": int((mask & observed).sum()),
            "occluded_cells": int(occluded.sum()),
            "surface_points": int(len(truth.surface_points)), "seen_points": int(truth.seen.sum()),
        },
        "methods": methods,
    }  # fmt: skip
    return Evaluation(report, run, truth, occupied, occluded, roc)


def add_octomap(run: RunGrids, frames: Iterable[Frame], cfg) -> None:
    """Build the OctoMap baseline on the same frames (same range limits) and resolution;
    never-observed cells are 0.5."""
    from hfrecon.mapping.octomap_baseline import octomap_grid

    lo, hi = cfg.workspace.min_range, cfg.workspace.max_range

    def cropped():
        for f in frames:
            r = np.linalg.norm(f.points, axis=1)
            yield Frame(f.stamp_ns, f.T_world_sensor, f.points[(r >= lo) & (r <= hi)])

    grid = octomap_grid(cropped(), run.spec, run.spec.resolution)
    run.grids["octomap"] = np.asarray(grid, np.float32)


def evaluate_run(
    run_dir: Path,
    truth_path: Path | None = None,
    *,
    octomap: bool = False,
    threshold_m: float | None = None,
    level: float | None = None,
) -> Evaluation:
    """Load a run folder and its truth, ray-cast the log for the observed cells, score all
    (surfaces and occupied cells at `level`, default the run's `meshing.level`)."""
    run = load_run(run_dir)
    truth = Truth.load(Path(truth_path) if truth_path else default_truth_path(run))
    cfg = run_config(run)
    log = run.log_path
    observed = None
    if log is not None and log.exists():
        frames = log_frames(log, cfg)
        observed = observed_mask(
            frames, run.spec, min_range=cfg.workspace.min_range,
            max_range=cfg.workspace.max_range, max_frames=cfg.max_frames,
        )  # fmt: skip
        if octomap:
            add_octomap(run, _limited(log_frames(log, cfg), cfg.max_frames), cfg)
    elif octomap:
        raise InputError(f"--octomap needs the run's log, but {log} is not there")
    level = float(level) if level is not None else float(cfg.meshing.level)
    ev = evaluate_grids(run, truth, observed=observed, threshold_m=threshold_m, level=level)
    ev.report["run"]["truth"] = str(truth_path or default_truth_path(run))
    return ev


def _limited(frames: Iterable[Frame], n: int | None) -> Iterable[Frame]:
    for i, f in enumerate(frames):
        if n is not None and i >= n:
            return
        yield f


# --- report -----------------------------------------------------------------------------------

TABLE_COLUMNS = (
    ("ROC-AUC", ("occupancy", "roc_auc")),
    ("best F1", ("occupancy", "best_f1")),
    ("F-score", ("surface", "fscore")),
    ("F seen", ("surface", "seen", "fscore")),
    ("F unseen", ("surface", "unseen", "fscore")),
    ("recall seen", ("surface", "seen", "recall")),
    ("recall unseen", ("surface", "unseen", "recall")),
    ("precision seen", ("surface", "seen", "precision")),
    ("Chamfer seen m", ("surface", "seen", "chamfer_m")),
    ("Chamfer unseen m", ("surface", "unseen", "chamfer_m")),
    ("occluded FP", ("occluded", "fp_cells")),
)


def lookup(report: dict[str, Any], dotted: str) -> Any:
    """`report` value at a dotted path such as 'methods.fused.surface.fscore' (None if absent)."""
    node: Any = report
    for part in dotted.split("."):
        if not isinstance(node, dict) or part not in node:
            return None
        node = node[part]
    return node


def _fmt(value: Any) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.3f}"
    return str(value)


def table_rows(report: dict[str, Any]) -> list[list[str]]:
    """One row per scored method: label then the TABLE_COLUMNS values as text."""
    rows = []
    for m in report["methods"].values():
        if "skipped" in m:
            continue
        rows.append([m["label"]] + [_fmt(lookup(m, ".".join(p))) for _, p in TABLE_COLUMNS])
    return rows


def markdown_table(report: dict[str, Any], first: str = "method", prefix: list[str] | None = None):
    """The report's table as Markdown (`prefix` cells go before each row, e.g. the run name)."""
    head = [first] + [c for c, _ in TABLE_COLUMNS]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for row in table_rows(report):
        lines.append("| " + " | ".join((prefix or []) + row) + " |")
    return "\n".join(lines)


def report_markdown(report: dict[str, Any]) -> str:
    """The Markdown file written beside the JSON: settings, then the table."""
    s, c = report["settings"], report["counts"]
    lines = [
        f"# Evaluation of `{report['run']['stem']}`",
        "",
        f"F-score threshold {s['threshold_m']:.3f} m; surface band +-{s['band_m']:.3f} m; "
        f"iso level {s['level']} (0.5 = unknown is never occupied); observed cells from "
        f"{s['observed_from']}; {c['occluded_cells']} of {c['target_cells']} target cells "
        f"occluded; {c['seen_points']} of {c['surface_points']} true surface samples seen.",
        "",
        markdown_table(report),
        "",
    ]
    skipped = [f"{k}: {v['skipped']}" for k, v in report["methods"].items() if "skipped" in v]
    if skipped:
        lines += ["Not scored: " + "; ".join(skipped), ""]
    return "\n".join(lines)


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write to a temporary file in the same folder, then rename over `path`."""
    import os

    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    try:
        tmp.write_bytes(data)
        os.replace(tmp, path)
    except OSError as e:
        tmp.unlink(missing_ok=True)
        from hfrecon.errors import OutputError

        raise OutputError(f"{path}: cannot write ({e.strerror})") from None


def write_outputs(ev: Evaluation, out_dir: Path | None = None, plots: bool = True) -> list[Path]:
    """Write `<stem>.eval.json`, `<stem>.eval.md` and the PNG plots; returns the paths."""
    out_dir = Path(out_dir or ev.run.run_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    stem = ev.run.stem
    paths = [out_dir / f"{stem}.eval.json", out_dir / f"{stem}.eval.md"]
    atomic_write_bytes(paths[0], (json.dumps(ev.report, indent=2) + "\n").encode())
    atomic_write_bytes(paths[1], report_markdown(ev.report).encode())
    if plots:
        from hfrecon import evaluation_plots

        paths += evaluation_plots.write_plots(ev, out_dir)
    return paths


# --- quality floors (CI gates) --------------------------------------------------------------


def check_floors(
    reports: dict[str, dict[str, Any]], floors: dict[str, Any]
) -> list[tuple[str, Any, str, bool]]:
    """Compare reports (run name -> eval report) with a floors table.

    `floors` is `{run: {"min": {"method.dotted.key": floor}, "max": {...: ceiling},
    "above": {"method.key": "other_method.key"}}}` (the layout of `tests/quality_floors.toml`;
    other keys of a run, such as its log and pipelines, are ignored here); returns
    (run.key, measured, bound text, passed) rows. A run or value that is missing fails: a gate
    that cannot be measured must not pass."""
    rows = []
    for run, bounds in floors.items():
        report = reports.get(run)

        def get(key: str, report=report) -> Any:
            return lookup(report, f"methods.{key}") if report else None

        for kind, sign in (("min", ">="), ("max", "<=")):
            for key, bound in bounds.get(kind, {}).items():
                value = get(key)
                ok = value is not None and (value >= bound if kind == "min" else value <= bound)
                rows.append((f"{run}.{key}", value, f"{sign} {bound}", bool(ok)))
        for key, other in bounds.get("above", {}).items():
            value, ref = get(key), get(other)
            ok = value is not None and ref is not None and value > ref
            rows.append((f"{run}.{key}", value, f"> {other} ({_fmt(ref)})", bool(ok)))
    return rows
