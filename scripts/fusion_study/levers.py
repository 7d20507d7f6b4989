"""Issue 16 fusion study, third pass: what the levers of this pass need from the log.

`attach_log` replays a dive's log once (cached under RESULTS/_log/<dive>.npz) for the cells a
sensor ray crossed (`hfrecon evaluate`'s own `observed_mask`, on the run's whole grid, then
cropped: the occluded false positives are then evaluate's to the cell) and the sonar's positions
(where the "unseen half" of the target is). The tie-break signals rank the cells no expert has
information on (`hfrecon.fusion.tie_break` is what ships)."""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from hfrecon.evaluation import baselines, runs
from hfrecon.evaluation.observed import observed_mask

from .dives import Dive


def _crop_slices(run) -> tuple[slice, ...]:
    from .dives import PAD

    where = np.argwhere(run.target_mask)
    lo = np.maximum(where.min(axis=0) - PAD, 0)
    hi = np.minimum(where.max(axis=0) + 1 + PAD, np.asarray(run.spec.shape))
    return tuple(slice(int(a), int(b)) for a, b in zip(lo, hi, strict=True))


def attach_log(dive: Dive, run_dir: Path, cache: Path) -> None:
    """dive.observed (crop, bool) and dive.origins (F, 3) world sonar positions, from the log."""
    path = cache / "_log" / f"{dive.name}.npz"
    if not path.exists():
        t0 = time.perf_counter()
        run = runs.load_run(run_dir)
        cfg = runs.run_config(run)
        log = run.log_path
        assert log is not None and log.exists(), f"{run_dir}: the run's log is not there"
        origins: list[np.ndarray] = []

        def watch(frames):
            for f in frames:
                origins.append(np.asarray(f.origin_world, np.float64))
                yield f

        lo, hi, n = cfg.workspace.min_range, cfg.workspace.max_range, cfg.max_frames
        frames = baselines.cropped(baselines.limited(runs.log_frames(log, cfg), n), lo, hi)
        obs = observed_mask(watch(frames), run.spec)[_crop_slices(run)]
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(path, observed=obs, origins=np.asarray(origins))
        print(f"  {dive.name}: log replayed in {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    data = np.load(path)
    dive.observed = np.asarray(data["observed"], bool)
    dive.origins = np.asarray(data["origins"], np.float64)


def plane_side(dive: Dive, points: np.ndarray) -> np.ndarray:
    """Signed distance (m) of world points to the target's symmetry plane (sign: arbitrary
    but fixed per dive). M = I - 2 n n^T + 2 d n, so n . (x - M x) / 2 = n . x - d."""
    assert dive.M is not None
    R, t = dive.M[:3, :3], dive.M[:3, 3]
    w, v = np.linalg.eigh(0.5 * (R + R.T))
    n = v[:, int(np.argmin(w))]  # the eigenvalue -1
    d = 0.5 * float(n @ t)
    return np.asarray(points, np.float64) @ n - d


def unseen_half(dive: Dive, min_share: float = 0.8) -> np.ndarray:
    """Cells of the crop on the far side of the symmetry plane from the sonar, where at least
    `min_share` of the frames were on one side (side passes); all False otherwise (orbits)."""
    assert dive.origins is not None
    s = plane_side(dive, dive.origins)
    share = float(np.mean(s > 0)) if len(s) else 0.5
    if max(share, 1.0 - share) < min_share:
        return np.zeros(dive.spec.shape, bool)
    sign = 1.0 if share >= 0.5 else -1.0
    cells = plane_side(dive, dive.spec.centres()).reshape(dive.spec.shape)
    return sign * cells < 0


def hit_distance(dive: Dive) -> np.ndarray:
    """Distance (cells) from every crop cell to the nearest cell with a (mirrored) hit."""
    from scipy.ndimage import distance_transform_edt

    hits = dive.grids["hits"] > 0
    if not hits.any():
        return np.full(dive.spec.shape, np.inf)
    return np.asarray(distance_transform_edt(~hits), np.float64)


def hull_distance(dive: Dive) -> np.ndarray:
    """|signed distance| (cells) of every crop cell to the convex hull of the cells with a
    (mirrored) hit inside the target mask (inside: distance to the nearest facet plane)."""
    from scipy.spatial import ConvexHull, QhullError

    pts = np.argwhere((dive.grids["hits"] > 0) & dive.mask).astype(np.float64)
    if len(pts) < 4:
        return np.full(dive.spec.shape, np.inf)
    try:
        eq = ConvexHull(pts).equations  # (F, 4): unit normal . x + offset <= 0 inside
    except QhullError:
        return np.full(dive.spec.shape, np.inf)
    idx = np.indices(dive.spec.shape).reshape(3, -1).T.astype(np.float64)
    out = np.empty(len(idx))
    for a in range(0, len(idx), 200_000):
        out[a : a + 200_000] = (idx[a : a + 200_000] @ eq[:, :3].T + eq[:, 3]).max(axis=1)
    return np.abs(out).reshape(dive.spec.shape)


def tie_signal(dive: Dive, tie: tuple) -> np.ndarray:
    """The variant's tie-break signal in [0, 1] (1: at the evidence)."""
    kind, length = str(tie[0]), float(tie[1])
    if kind == "hit":
        d = hit_distance(dive)
    elif kind == "hull":
        d = hull_distance(dive)
    else:  # "both": the hull's boundary first, the hits within it
        return 0.5 * (np.exp(-hull_distance(dive) / length) + np.exp(-hit_distance(dive) / length))
    return np.exp(-d / length)


def _levers() -> dict:
    from dataclasses import replace

    from .variants import BASE

    mw3 = replace(BASE, mirror_weight=3.0)  # pipelines/unseen-mirror.toml
    return {
        "tb3": replace(BASE, tie=("hit", 3.0)),  # fusion.tie_break: hits and depth in the box
        "tb5": replace(BASE, tie=("hit", 5.0)),
        "tb10": replace(BASE, tie=("hit", 10.0)),
        "tb_hull2": replace(BASE, tie=("hull", 2.0)),
        "tb_hull5": replace(BASE, tie=("hull", 5.0)),
        "tb_both3": replace(BASE, tie=("both", 3.0)),
        "tb_post5": replace(BASE, tie=("hitpost", 5.0)),  # after the ridge: the same
        "tb_post5_k0": replace(BASE, tie=("hitpost", 5.0, 0)),  # every cell below 0.5
        "tb_post5_k1": replace(BASE, tie=("hitpost", 5.0, 1)),  # beyond 1 cell of P > 0.5
        "tb_far5": replace(BASE, tie=("hitfar", 5.0)),
        "tb_hull_post5": replace(BASE, tie=("hullpost", 5.0)),
        "base_rs085": replace(BASE, ridge_sigma=0.85),
        "base_rs12": replace(BASE, ridge_sigma=1.2),
        "rs1_tb": replace(BASE, ridge_sigma=1.0, tie=("hit", 5.0)),
        "rs12_mw3": replace(mw3, ridge_sigma=1.2),
        "rs1_mw3": replace(mw3, ridge_sigma=1.0),
        "rs12_mw2": replace(BASE, mirror_weight=2.0, ridge_sigma=1.2),
        "rs12_mw3_loc9": replace(mw3, mirror_local=9, ridge_sigma=1.2),
        "base_rs15": replace(BASE, ridge_sigma=1.5),
        "rs12_mw25": replace(BASE, mirror_weight=2.5, ridge_sigma=1.2),
        "rs15_mw3": replace(mw3, ridge_sigma=1.5),
        "rs15_mw25": replace(BASE, mirror_weight=2.5, ridge_sigma=1.5),
        "rs12_mw2_tb": replace(BASE, mirror_weight=2.0, ridge_sigma=1.2, tie=("hit", 5.0)),
        "tb5_mw3_loc9": replace(mw3, mirror_local=9, tie=("hit", 5.0)),
        "mw3_half": replace(mw3, mirror_half=0.8),
        "mw2_half": replace(BASE, mirror_weight=2.0, mirror_half=0.8),
        "mw3_loc9": replace(mw3, mirror_local=9),
        "mw3_loc15": replace(mw3, mirror_local=15),
        "mw4_loc9": replace(BASE, mirror_weight=4.0, mirror_local=9),
        "mw4_half": replace(BASE, mirror_weight=4.0, mirror_half=0.8),
    } | _fourth(replace(BASE, mirror_weight=2.0, ridge_sigma=1.2, tie=("hit", 5.0)))


def _fourth(default) -> dict:
    """The fourth pass: the default since 2026-12-23 (`d`) and the count expert that subtracts
    the rays through a cell without a return (passes.py)."""
    from dataclasses import replace

    out = {"d": default}
    for f in ("logit", "hits", "sqrt_hits"):
        out[f"d_r{f}"] = replace(default, ridge_field=f)
    for k in (10, 30, 100):
        for lo in (0.2, 0.05):
            out[f"d_pf{k}_{lo:g}"] = replace(default, pass_floor=(0.3, k, lo))
            out[f"d_pfr{k}_{lo:g}"] = replace(default, pass_floor=(0.3, k, lo, "raw"))
    pf = replace(default, pass_floor=(0.3, 30, 0.05))
    out["d_mf100"] = replace(default, min_faces=100)
    out["d_pfs30_0.05"] = replace(default, pass_floor=(0.3, 30, 0.05, "seen"))
    out["d_pfs30_0.05_rlogit"] = replace(default, pass_floor=(0.3, 30, 0.05, "seen"),
                                         ridge_field="logit")  # fmt: skip
    out["d_pf_rlogit"] = replace(pf, ridge_field="logit")
    out["pf_rlogit"] = replace(pf, ridge_field="logit", note="the same with passes.py's PassTally")
    out["pf_rlogit_rs15_mw3"] = replace(pf, ridge_field="logit", ridge_sigma=1.5, mirror_weight=3.0)
    out["d_pf10_rlogit"] = replace(pf, ridge_field="logit", pass_floor=(0.3, 10, 0.05))
    out["d_pf30_01_rlogit"] = replace(pf, ridge_field="logit", pass_floor=(0.3, 30, 0.01))
    out["d_pf_rlogit_rs15"] = replace(pf, ridge_field="logit", ridge_sigma=1.5)
    out["d_pf_rlogit_mw25"] = replace(pf, ridge_field="logit", mirror_weight=2.5)
    out["d_pf_rlogit_mw3"] = replace(pf, ridge_field="logit", mirror_weight=3.0)
    out["d_pf_rlogit_mf100"] = replace(pf, ridge_field="logit", min_faces=100)
    out["d_rlogit_mf100"] = replace(default, ridge_field="logit", min_faces=100)
    for k in (0.5, 1, 2):
        out[f"d_rl{k:g}"] = replace(default, ridge_field=f"logit+{k:g}")
    for sc in (2.0, 3.0):
        out[f"d_rlogit_s{sc:g}"] = replace(default, ridge_field="logit", count_scale=sc)
    for rs in (1.5, 2.0):
        out[f"d_rlogit_rs{rs:g}"] = replace(default, ridge_field="logit", ridge_sigma=rs)
    for stop in (0.3, 0.6):
        for beta in (0.02, 0.05, 0.1):
            out[f"d_p{stop:g}_{beta:g}"] = replace(default, passes=(stop, beta))
    return out


LEVERS = _levers()
