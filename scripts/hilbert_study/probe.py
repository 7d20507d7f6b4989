#!/usr/bin/env python3
"""Where the Hilbert map's surface lies, and what a readout temperature does (issue 16), from the
cache of `suite.py prepare` (the baseline run's grids) and the run folders.

    probe.py profile CACHE DIVE ...       # mean P along the true normals; where the wrong mesh lies
    probe.py levels CACHE DIVE ...        # Hilbert-only F at several iso-levels, and ridge-thinned
    probe.py temper CACHE RUNS OUT.json T[,T] MW DIVE ...
        # the run's hilbert and mirror grids read at temperature T (sigmoid(logit P / T)),
        # re-fused with the run's rule, counts, P_g and gate weight; MW > 0 sets the unseen
        # mirror weight to MW * T (0: the run's); T = 1 reproduces the run's fused grid
    probe.py calib CACHE GRIDS FREE OUT.json SPEC DIVE ...
        # GRIDS' hilbert and mirror grids (a run folder, or `suite.py variant --save`'s) at
        # temperature T, fused with the fusion's calibration: SPEC "T=2,hw=2,mw=2,blur=0"
    probe.py seed CACHE RUNS OUT.json DIVE ...   # the seed's product P_h P_g of a run's grids
    probe.py floors BASE_RUNS NEW_RUNS [SEED.json]   # Hilbert-only floors, mirror F, seed F
    probe.py table RUNS QUICK.json        # hit counts and the run's Hilbert-only vs a variant's
    probe.py fused RUNS FULL.json [...]   # the run's fused map vs a variant's (suite.py full)
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
from scipy.ndimage import map_coordinates

from hfrecon import fusion
from hfrecon.config import PipelineConfig
from hfrecon.evaluation import runs
from hfrecon.evaluation.metrics import (
    MeshDistance,
    TruthIndex,
    extract_surface,
    sample_surface,
    surface_metrics,
)
from hfrecon.evaluation.scoring import evaluate_grids
from hfrecon.meshing import Mesher
from hfrecon.truth import Truth
from hfrecon.types import GridSpec

OFFSETS = (-0.4, -0.2, -0.1, 0.0, 0.1, 0.2, 0.4)  # m along the true outward normal
LEVELS = (0.6, 0.65, 0.7, 0.75, 0.8, 0.85, 0.9)
TAU = 0.3  # evaluate's surface tolerance at 0.1 m cells


def _load(cache: Path, d: str):
    c = np.load(cache / f"{d}.npz")
    meta = json.loads((cache / f"{d}.json").read_text())
    cfg = PipelineConfig.model_validate(meta["config"])
    nx, ny, nz = (int(s) for s in c["shape"])
    spec = GridSpec(c["origin"], float(c["resolution"]), (nx, ny, nz))
    return c, meta, cfg, spec, Truth.load(Path(meta["truth"]))


def profile(cache: Path, dives: list[str]) -> None:
    print("offsets (m, + = outward):", OFFSETS)
    for d in dives:
        c, _, cfg, spec, t = _load(cache, d)
        idx, mesher = TruthIndex.build(t), Mesher.from_config(cfg.meshing)
        assert t.surface_normals is not None
        p, n = t.surface_points[t.seen], t.surface_normals[t.seen]
        for name in ("hilbert", "hit_counts"):
            g = c[name].astype(np.float64)
            prof = [
                map_coordinates(
                    g, ((p + s * n - spec.origin) / spec.resolution - 0.5).T, order=1
                ).mean()
                for s in OFFSETS
            ]
            pred = sample_surface(extract_surface(g, spec, c["mask"], 0.6, mesher), spec.resolution)
            dd = idx.target_dist(pred)
            keep = ~idx.on_seabed(pred, dd, TAU)
            pred, dd = pred[keep], dd[keep]
            bad = dd > TAU
            above_seabed = MeshDistance(t.seabed)(pred[bad]) if len(t.seabed.faces) else None
            slab = (
                int(((above_seabed > TAU) & (above_seabed <= 0.6)).sum())
                if above_seabed is not None
                else 0
            )
            print(f"{d} {name}: P " + " ".join(f"{x:.2f}" for x in prof)
                  + f" | mesh precision {1 - bad.mean():.3f}, wrong samples {int(bad.sum())}"
                  f", of them 0.3-0.6 m above the seabed {slab}", flush=True)  # fmt: skip


def levels(cache: Path, dives: list[str]) -> None:
    print("levels", LEVELS, "then ridge at 0.6", flush=True)
    for d in dives:
        c, _, cfg, spec, t = _load(cache, d)
        idx, mesher, g, mask = (
            TruthIndex.build(t),
            Mesher.from_config(cfg.meshing),
            c["hilbert"],
            c["mask"],
        )
        out = []
        for grid, lv in [(g, lv) for lv in LEVELS] + [(mesher.surface_grid(g, mask), 0.6)]:
            s = surface_metrics(
                extract_surface(grid, spec, mask, lv, mesher), idx, TAU, spec.resolution
            )
            out.append(f"{s['fscore']:.3f}({s['precision']:.2f}/{s['recall']:.2f})")
        print(d, " ".join(out), flush=True)


def _temper(p: np.ndarray, T: float) -> np.ndarray:
    if T == 1.0:
        return p
    q = np.clip(p.astype(np.float64), 1e-7, 1 - 1e-7)
    return (1 / (1 + np.exp(-np.log(q / (1 - q)) / T))).astype(np.float32)


def temper(cache: Path, runs_dir: Path, out: Path, Ts: list[float], mw: float, dives: list[str]):
    res = json.loads(out.read_text()) if out.exists() else {}
    for d in dives:
        c, meta, cfg, spec, truth = _load(cache, d)
        z = np.load(runs_dir / d / f"{d}.fused.npz")
        mask, w, mw0 = (
            c["mask"],
            float(meta.get("prior_weight", 1.0)),
            cfg.fusion.mirror_weight_unseen,
        )
        mesher = Mesher.from_config(cfg.meshing)
        for T in Ts:
            key = f"{d}@{T:g}" + (f"mw{mw * T:g}" if mw else "")
            if key in res:
                continue
            cfg.fusion.mirror_weight_unseen = mw * T if mw else mw0
            rule = fusion.rule_from_config(cfg.fusion)
            g = {"hilbert": _temper(z["hilbert"], T), "mirror": _temper(z["mirror"], T),
                 "prior": z["prior"], "counts": z["counts"]}  # fmt: skip
            fused = fusion.fuse(g, mask, rule, list(cfg.fusion.experts), prior_weight=w)
            f = fusion.order_ties(rule, mesher.surface_grid(fused, mask), g, mask)
            if T == 1.0 and not mw:
                print(d, "T = 1 reproduces the run's fused grid:", np.array_equal(f, z["fused"]))
            rg = runs.RunGrids(Path("."), d, spec, {"hilbert": g["hilbert"], "fused": f}, mask)
            ev = evaluate_grids(rg, truth, observed=c["observed"], level=float(cfg.meshing.level),
                                mesher=mesher)  # fmt: skip
            res[key] = {k: _numbers(m) for k, m in ev.report["methods"].items()}
            out.write_text(json.dumps(res, indent=1))
            print(key, {k: round(v["F"], 3) for k, v in res[key].items()}, flush=True)


def _grid_file(grids: Path, d: str) -> Path:
    run = grids / d / f"{d}.fused.npz"  # a run folder, else a `suite.py variant --save` folder
    return run if run.exists() else grids / f"{d}.npz"


def calib(cache: Path, grids: Path, free_dir: Path, out: Path, spec: str, dives: list[str]):
    """The Hilbert and mirror grids of `grids` read at temperature T (spec "T=2"), fused by the
    default rule with the fusion's calibration and overrides in `spec` (hw = hilbert_weight,
    mw = mirror_weight, blur = expert_blur_cells, any other FusionConfig field by name), with
    the cache's counts, P_g and gate weight and the pass tally's free grid of `free_dir`, ridge
    and tie order as `process` writes them; scored: Hilbert-only, the fused map, the seed's
    product (P_h P_g, ridge-thinned)."""
    alias = {"hw": "hilbert_weight", "mw": "mirror_weight", "blur": "expert_blur_cells"}
    kv = dict(x.split("=", 1) for x in spec.split(",") if x)
    T = float(kv.pop("T", 1.0))
    res = json.loads(out.read_text()) if out.exists() else {}
    for d in dives:
        key = f"{d}@{spec}"
        if key in res:
            continue
        c, meta, cfg, gspec, truth = _load(cache, d)
        for k, v in kv.items():
            setattr(cfg.fusion, alias.get(k, k), json.loads(v))
        z = np.load(_grid_file(grids, d))
        free = np.load(free_dir / f"{d}.npz")["free"]
        mask, w = c["mask"], float(meta.get("prior_weight", 1.0))
        mesher = Mesher.from_config(cfg.meshing)
        rule = fusion.rule_from_config(cfg.fusion)
        g = {"hilbert": _temper(z["hilbert"], T), "mirror": _temper(z["mirror"], T),
             "prior": c["prior"], "counts": c["counts"]}  # fmt: skip
        fused = fusion.fuse(g, mask, rule, list(cfg.fusion.experts), prior_weight=w, free=free)
        f = fusion.order_ties(rule, mesher.surface_grid(fused, mask), g, mask)
        same = np.array_equal(f, z["fused"]) if "fused" in z else None
        prod = fusion.get_rule("product")
        seed = mesher.surface_grid(
            fusion.fuse(g, mask, prod, ["hilbert", "prior"], prior_weight=1.0), mask
        )
        rg = runs.RunGrids(Path("."), d, gspec, {"hilbert": g["hilbert"], "fused": f}, mask)
        ev = evaluate_grids(rg, truth, observed=c["observed"], level=float(cfg.meshing.level),
                            mesher=mesher)  # fmt: skip
        res[key] = {k: _numbers(m) for k, m in ev.report["methods"].items()}
        sg = runs.RunGrids(Path("."), d, gspec, {"fused": seed}, mask)
        ev = evaluate_grids(sg, truth, observed=c["observed"], level=float(cfg.meshing.level),
                            mesher=mesher)  # fmt: skip
        res[key]["seed"] = _numbers(ev.report["methods"]["fused"])
        res[key]["same_fused"] = same
        res[key]["fused_max_abs_diff"] = (
            float(np.abs(f.astype(np.float64) - z["fused"]).max()) if "fused" in z else None
        )
        out.write_text(json.dumps(res, indent=1))
        print(key, {k: round(v["F"], 3) for k, v in res[key].items() if isinstance(v, dict)},
              "same fused:", same, flush=True)  # fmt: skip


def seed(cache: Path, runs_dir: Path, out: Path, dives: list[str]) -> None:
    """The seed's product P_h P_g (the prior in full, ridge-thinned as `process` meshes) from a
    run folder's grids, against the run's own Hilbert-only score (its eval.json)."""
    res = json.loads(out.read_text()) if out.exists() else {}
    for d in dives:
        if d in res:
            continue
        c, _, cfg, spec, truth = _load(cache, d)
        z = np.load(runs_dir / d / f"{d}.fused.npz")
        mask, mesher = z["target_mask"], Mesher.from_config(cfg.meshing)
        g = {"hilbert": z["hilbert"], "prior": z["prior"]}
        prod = fusion.get_rule("product")
        grid = mesher.surface_grid(fusion.fuse(g, mask, prod, list(g), prior_weight=1.0), mask)
        rg = runs.RunGrids(Path("."), d, spec, {"fused": grid}, mask)
        ev = evaluate_grids(rg, truth, observed=c["observed"], level=float(cfg.meshing.level),
                            mesher=mesher)  # fmt: skip
        h = _numbers(_eval(runs_dir, d)["hilbert"])
        res[d] = {"seed": _numbers(ev.report["methods"]["fused"]), "hilbert": h}
        out.write_text(json.dumps(res, indent=1))
        print(d, f"seed F {res[d]['seed']['F']:.3f} hilbert F {h['F']:.3f}", flush=True)


def floors(base: Path, new: Path, seed_json: Path | None) -> None:
    """Per dive of `new` (a suite run): Hilbert-only F and ROC-AUC of `base` and `new` against
    hit counts, the mirror expert's F, and the seed's product F (`probe.py seed` of the run
    whose fused map the seed's product equals) against the new Hilbert-only F."""
    sd = json.loads(seed_json.read_text()) if seed_json is not None else {}
    print("| dive | counts F / AUC | Hilbert F base / new | Hilbert AUC base / new | floor base "
          "/ new | mirror F base / new | seed F | seed >= Hilbert (new) |")  # fmt: skip
    print("|---" * 8 + "|")
    rows, ok = [], [0, 0, 0]
    dives = sorted(p.parent.name for p in new.glob("*/*.eval.json"))
    for d in dives:
        a, b = _eval(base, d), _eval(new, d)
        c = a["hit_counts"]
        cf, ca = c["surface"]["fscore"], c["occupancy"]["roc_auc"]
        h0, h1 = a["hilbert"], b["hilbert"]
        f0, f1 = h0["surface"]["fscore"], h1["surface"]["fscore"]
        a0, a1 = h0["occupancy"]["roc_auc"], h1["occupancy"]["roc_auc"]
        m0, m1 = a["mirror"]["surface"]["fscore"], b["mirror"]["surface"]["fscore"]
        sf = sd.get(d, {}).get("seed", {}).get("F", np.nan)
        p0, p1 = f0 >= cf and a0 >= ca, f1 >= cf and a1 >= ca
        ok = [ok[0] + p0, ok[1] + p1, ok[2] + bool(sf >= f1)]
        rows.append([cf, ca, f0, f1, a0, a1, m0, m1, sf])
        mark = " / ".join("yes" if x else "**no**" for x in (p0, p1))
        print(
            f"| {d} | {cf:.3f} / {ca:.3f} | {f0:.3f} / {f1:.3f} | {a0:.3f} / {a1:.3f} | {mark} "
            f"| {m0:.3f} / {m1:.3f} | {sf:.3f} | {'yes' if sf >= f1 else '**no**'} |"
        )  # noqa: E501
    m = np.nanmean(np.array(rows), axis=0)
    n = len(rows)
    print(f"| mean of {n} | {m[0]:.3f} / {m[1]:.3f} | {m[2]:.3f} / {m[3]:.3f} | {m[4]:.3f} / "
          f"{m[5]:.3f} | {ok[0]}/{n} / {ok[1]}/{n} | {m[6]:.3f} / {m[7]:.3f} | {m[8]:.3f} | "
          f"{ok[2]}/{n} |")  # fmt: skip


def _numbers(m: dict) -> dict:
    return {"F": m["surface"]["fscore"], "auc": m["occupancy"]["roc_auc"],
            "cellF": m["cell"]["fscore"], "unseen_recall": m["surface"]["unseen"]["recall"] or 0.0,
            "seen_precision": m["surface"]["seen"]["precision"] or 0.0,
            "occ_fp": m["occluded"]["fp_cells"]}  # fmt: skip


def _eval(runs_dir: Path, d: str) -> dict:
    return json.loads((runs_dir / d / f"{d}.eval.json").read_text())["methods"]


def table(runs_dir: Path, quick: Path) -> None:
    q = json.loads(quick.read_text())
    print("| dive | counts F | counts AUC | Hilbert F today | AUC today | Hilbert F variant "
          "| AUC variant | floors today | floors variant |")  # fmt: skip
    print("|---" * 9 + "|")
    rows, ok = [], [0, 0]
    for d in sorted(k for k in q if not k.startswith("_")):
        ev = _eval(runs_dir, d)
        c, h, v = ev["hit_counts"], ev["hilbert"], q[d]["hilbert"]
        r = [c["surface"]["fscore"], c["occupancy"]["roc_auc"], h["surface"]["fscore"],
             h["occupancy"]["roc_auc"], v["F"], v["auc"]]  # fmt: skip
        passed = [r[2] >= r[0] and r[3] >= r[1], r[4] >= r[0] and r[5] >= r[1]]
        ok = [a + b for a, b in zip(ok, passed, strict=True)]
        rows.append(r)
        marks = " | ".join("yes" if x else "**no**" for x in passed)
        print(f"| {d} | " + " | ".join(f"{x:.3f}" for x in r) + f" | {marks} |")
    m = np.mean(rows, axis=0)
    print(f"| mean of {len(rows)} | " + " | ".join(f"{x:.3f}" for x in m)
          + f" | {ok[0]}/{len(rows)} | {ok[1]}/{len(rows)} |")  # fmt: skip


def fused_table(runs_dir: Path, paths: list[Path]) -> None:
    res: dict = {}
    for p in paths:
        res |= {k: v for k, v in json.loads(p.read_text()).items() if not k.startswith("_")}
    keys = ("F", "cellF", "auc", "unseen_recall", "seen_precision")
    print(
        "| dive | fused F default / variant | cell F | ROC-AUC | unseen recall | seen precision |"
    )
    print("|---|---|---|---|---|---|")
    A, B = [], []
    for d in sorted(res):
        A.append([_numbers(_eval(runs_dir, d)["fused"])[k] for k in keys])
        B.append([res[d]["fused"][k] or 0.0 for k in keys])
        print(
            f"| {d} | "
            + " | ".join(f"{x:.3f} / {y:.3f}" for x, y in zip(A[-1], B[-1], strict=True))
            + " |"
        )
    a, b = np.mean(A, axis=0), np.mean(B, axis=0)
    print(
        f"| mean of {len(A)} | "
        + " | ".join(f"{x:.4f} / {y:.4f}" for x, y in zip(a, b, strict=True))
        + " |"
    )


def main(argv: list[str]) -> None:
    cmds = ("profile", "levels", "temper", "table", "fused", "calib", "seed", "floors")
    if not argv or argv[0] not in cmds:
        raise SystemExit(__doc__)
    cmd, a = argv[0], argv[1:]
    if cmd == "profile":
        profile(Path(a[0]), a[1:])
    elif cmd == "levels":
        levels(Path(a[0]), a[1:])
    elif cmd == "temper":
        Ts = [float(t) for t in a[3].split(",")]
        temper(Path(a[0]), Path(a[1]), Path(a[2]), Ts, float(a[4]), a[5:])
    elif cmd == "floors":
        floors(Path(a[0]), Path(a[1]), Path(a[2]) if len(a) > 2 else None)
    elif cmd == "seed":
        seed(Path(a[0]), Path(a[1]), Path(a[2]), a[3:])
    elif cmd == "calib":
        calib(Path(a[0]), Path(a[1]), Path(a[2]), Path(a[3]), a[4], a[5:])
    elif cmd == "table":
        table(Path(a[0]), Path(a[1]))
    else:
        fused_table(Path(a[0]), [Path(p) for p in a[1:]])


if __name__ == "__main__":
    main(sys.argv[1:])
