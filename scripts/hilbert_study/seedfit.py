#!/usr/bin/env python3
"""The seed's product in the calibrated world (issue 16, seventh pass): a tempered product of the
seed's two experts, logit P = a logit P_h + b logit P_g + c in the target box (the raw Hilbert
map outside it, as `fusion.fuse`), with (a, b, c) fitted by logistic regression of the true
occupancy (evaluate's surface band) on train-aircraft dives, never on the suite. P_h is the map
read untempered (the grid's logit times the run's `hilbert.temperature`). a = b = 1, c = 0 is the
normalised product of the two experts; b = 0, a = 1 / T is the Hilbert-only grid at temperature T.

    seedfit.py fit TRAIN_RUNS OUT.json            # the weights, per dive and pooled
    seedfit.py score RUNS FIT.json OUT.json T [DIVE ...]
        # per suite dive of RUNS (a default run folder): Hilbert-only at temperature T, the
        # seed's product P_h P_g (unfitted) and the fitted product, scored by evaluate_grids
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from hfrecon import fusion
from hfrecon.evaluation import runs
from hfrecon.evaluation.metrics import surface_band
from hfrecon.evaluation.scoring import evaluate_grids
from hfrecon.meshing import Mesher
from hfrecon.truth import Truth

_CLIP = 1e-6


def _logit(p: np.ndarray) -> np.ndarray:
    q = np.clip(np.asarray(p, np.float64), _CLIP, 1.0 - _CLIP)
    return np.log(q / (1.0 - q))


def _load(run_dir: Path):
    run = runs.load_run(run_dir)
    cfg = runs.run_config(run)
    truth = Truth.load(runs.default_truth_path(run))
    T = float(cfg.hilbert.temperature)
    return run, cfg, truth, _logit(run.grids["hilbert"]) * T, _logit(run.grids["prior"])


def _irls(X: np.ndarray, y: np.ndarray, balanced: bool = False, iters: int = 50) -> np.ndarray:
    """Logistic regression by Newton's method (deterministic): weights of the columns of X;
    `balanced`: the classes weighted to equal total weight (the level then sits at the
    balanced decision boundary instead of the occupied band's 2-5 % base rate)."""
    ridge = 1e-6
    sw = np.where(y > 0, 0.5 / y.mean(), 0.5 / (1 - y.mean())) if balanced else np.ones(len(y))
    w = np.zeros(X.shape[1])
    for _ in range(iters):
        p = 1.0 / (1.0 + np.exp(-(X @ w)))
        g = X.T @ (sw * (p - y)) + ridge * w
        H = (X * (sw * p * (1 - p))[:, None]).T @ X + ridge * np.eye(X.shape[1])
        step = np.linalg.solve(H, g)
        w -= step
        if np.abs(step).max() < 1e-9:
            break
    return w


def _features(run, truth, zh, zg):
    mask = run.target_mask
    occ, ign = surface_band(truth, run.spec, mask, 1.5)
    keep = mask & ~ign
    X = np.column_stack([zh[keep], zg[keep], np.ones(int(keep.sum()))])
    return X, occ[keep].astype(np.float64)


def fit(train: Path, out: Path) -> None:
    res, Xs, ys = {}, [], []
    for d in sorted(p.name for p in train.iterdir() if (p / f"{p.name}.fused.npz").exists()):
        run, _, truth, zh, zg = _load(train / d)
        X, y = _features(run, truth, zh, zg)
        res[d] = _irls(X, y).tolist()
        Xs.append(X)
        ys.append(y)
        print(d, "a b c =", np.round(res[d], 3), f"cells {len(y)} occupied {int(y.sum())}")
    X, y = np.concatenate(Xs), np.concatenate(ys)
    res["pooled"], res["balanced"] = _irls(X, y).tolist(), _irls(X, y, balanced=True).tolist()
    print("pooled a b c =", np.round(res["pooled"], 3), "balanced", np.round(res["balanced"], 3))
    out.write_text(json.dumps(res, indent=1))


def _numbers(m: dict) -> dict:
    return {"F": m["surface"]["fscore"], "auc": m["occupancy"]["roc_auc"],
            "cellF": m["cell"]["fscore"]}  # fmt: skip


def score(runs_dir: Path, fit_json: Path, out: Path, T: float, dives: list[str]) -> None:
    fits = json.loads(fit_json.read_text())
    res = json.loads(out.read_text()) if out.exists() else {}
    dives = dives or sorted(p.parent.name for p in runs_dir.glob("*/*.eval.json"))
    for d in dives:
        if d in res:
            continue
        run, cfg, truth, zh, zg = _load(runs_dir / d)
        mask, mesher = run.target_mask, Mesher.from_config(cfg.meshing)
        h = run.grids["hilbert"]
        two = {"hilbert": h, "prior": run.grids["prior"]}
        prod = fusion.fuse(two, mask, fusion.get_rule("product"), list(two), prior_weight=1.0)
        fitted = {}
        for key in ("pooled", "balanced"):
            a, b, c = fits[key]
            fitted[key] = np.array(h, np.float32)
            fitted[key][mask] = 1.0 / (1.0 + np.exp(-(a * zh[mask] + b * zg[mask] + c)))
        hT = (1.0 / (1.0 + np.exp(-zh / T))).astype(np.float32)
        hT[h == 0.5] = 0.5
        # the two products meshed as `process` meshes a fused grid (the ridge); the Hilbert-only
        # grids as `evaluate` scores the run's (at the level), slots named for evaluate_grids
        grids = {"fused": mesher.surface_grid(prod, mask), "mirror": hT}
        grids["prior"] = mesher.surface_grid(fitted["pooled"], mask)
        grids["counts"] = mesher.surface_grid(fitted["balanced"], mask)
        rg = runs.RunGrids(runs_dir / d, d, run.spec, grids, mask)
        every = np.ones(mask.shape, bool)  # F, cell F and ROC-AUC do not read `observed`
        ev = evaluate_grids(
            rg, truth, observed=every, level=float(cfg.meshing.level), mesher=mesher
        )
        m = ev.report["methods"]
        counts = json.loads((runs_dir / d / f"{d}.eval.json").read_text())["methods"]
        res[d] = {"seed": _numbers(m["fused"]), "fitted": _numbers(m["prior"]),
                  "balanced": _numbers(m["counts"]),
                  "hilbert_T": _numbers(m["mirror"]), "hilbert_1": _numbers(counts["hilbert"]),
                  "counts": _numbers(counts["hit_counts"])}  # fmt: skip
        out.write_text(json.dumps(res, indent=1))
        r = res[d]
        print(d, " ".join(f"{k} {r[k]['F']:.3f}/{r[k]['auc']:.3f}" for k in r), flush=True)


def main(argv: list[str]) -> None:
    if argv[:1] == ["fit"]:
        fit(Path(argv[1]), Path(argv[2]))
    elif argv[:1] == ["score"]:
        score(Path(argv[1]), Path(argv[2]), Path(argv[3]), float(argv[4]), argv[5:])
    else:
        raise SystemExit(__doc__)


if __name__ == "__main__":
    main(sys.argv[1:])
