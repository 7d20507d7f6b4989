#!/usr/bin/env python3
"""Hilbert-map variants on the development suite (issue 16), scored as `hfrecon evaluate` does.

`prepare` caches per dive, once, what does not depend on the Hilbert map: the default run's
grid, target mask and P_g (from a default run folder of `hfrecon batch pipelines/suite-dev.toml`),
the ray-cast observed cells and the hit-count baselines (read from the log as `evaluate` reads
it). `variant` re-runs the pipeline's crop + Hilbert map + mirror expert on each log with
`hilbert.*` overrides, builds the fused grids of the default rule (with the cached P_g) and of
the seed's product, and scores Hilbert-only, the seed's product and the default fused map with
`hfrecon.evaluation.evaluate_grids`. With no override the fused grid equals the run's (checked).

    suite.py prepare RUNS CACHE [DIVE ...]
    suite.py variant CACHE OUT.json [--dives a,b] [--levels 0.7,0.8] [--save GRIDS]
                                  [-- hilbert.key=value ...]  (GRIDS/<dive>.npz: hilbert,
                                  mirror, free, fused grids of the variant, for probe.py calib)
                                  (fusion.key=value: the fused map's rule, e.g. its mirror weight)
    suite.py table OUT.json [OUT2.json ...]
    suite.py compare RUNS QUICK.json [FULL.json]   # the per-dive floors table of the dev note
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from hfrecon import fusion
from hfrecon.config import PipelineConfig
from hfrecon.evaluation import baselines, runs
from hfrecon.evaluation.observed import observed_mask
from hfrecon.evaluation.scoring import evaluate_grids
from hfrecon.meshing import Mesher
from hfrecon.truth import Truth


def prepare(runs_dir: Path, cache: Path, dives: list[str]) -> None:
    cache.mkdir(parents=True, exist_ok=True)
    dives = dives or sorted(p.name for p in runs_dir.iterdir() if p.is_dir())
    for d in dives:
        t0 = time.perf_counter()
        run = runs.load_run(runs_dir / d)
        cfg = runs.run_config(run)
        if run.T_world_target is None or run.log_path is None:
            raise SystemExit(f"{d}: the run records no target pose or no log")
        lo, hi = cfg.workspace.min_range, cfg.workspace.max_range
        counter = baselines.HitCounter(
            run.spec, baselines.symmetry_transform(run.T_world_target, cfg.target)
        )
        frames = counter.watch(baselines.cropped(runs.log_frames(run.log_path, cfg), lo, hi))
        observed = observed_mask(frames, run.spec)
        g = counter.grids()
        np.savez_compressed(
            cache / f"{d}.npz",
            origin=run.spec.origin, resolution=run.spec.resolution, shape=run.spec.shape,
            mask=run.target_mask, observed=observed, prior=run.grids["prior"],
            fused=run.grids["fused"], hilbert=run.grids["hilbert"], counts=run.grids["counts"],
            hit_counts=g["hit_counts"], hits_mirror=g["hits_mirror"],
        )  # fmt: skip
        summary = json.loads(next((runs_dir / d).glob("*.summary.json")).read_text())
        gate = (summary.get("prior_gate") or {}).get("final") or {}
        meta = {"log": str(run.log_path), "truth": str(runs.default_truth_path(run)),
                "config": cfg.model_dump(mode="json"),
                "prior_weight": float(gate.get("weight", 1.0))}  # fmt: skip
        (cache / f"{d}.json").write_text(json.dumps(meta))
        print(f"{d}: {time.perf_counter() - t0:.1f} s", flush=True)


def _grids(meta: dict, overrides: dict, spec, mask, prior, counts):
    """Hilbert, mirror, default-fused and seed-product grids of one dive under `overrides`: the
    fused grid as `process` writes it (the run's count expert and final prior weight, the ridge,
    the tie order), so with no override it is the run's grid."""
    from hfrecon.mapping import HilbertMap
    from hfrecon.pipeline import ReconPipeline
    from hfrecon.pipeline_parts import Timer

    data = json.loads(json.dumps(meta["config"]))
    overrides = dict(overrides)
    oracle = overrides.pop("oracle_ratio", False)  # hit_ratio read from the log's final tallies
    lowest = overrides.pop("seabed_lowest", True)  # False: the seabed is the densest layer (11th)
    for key, val in overrides.items():  # "fusion.x" keys go to the fusion section
        section, _, name = key.rpartition(".")
        data[section or "hilbert"][name] = val
    cfg = PipelineConfig.model_validate(data)
    experts: list[str] = list(cfg.fusion.experts)
    cfg.fusion.experts = [e for e in cfg.fusion.experts if e != "prior"]
    hm = HilbertMap.from_config(cfg.hilbert, seed=cfg.seed)
    hm._seabed.lowest = bool(lowest)
    pipe = ReconPipeline.from_config(cfg, hilbert=hm)
    if oracle:  # a first replay collects the tallies; the map's gates then read the final ones
        first = HilbertMap.from_config(cfg.hilbert, seed=cfg.seed)
        for frame in runs.log_frames(Path(meta["log"]), cfg):
            pts, _ = pipe._crop(frame)
            if len(pts):
                first._ratio.apply(np.asarray(frame.origin_world, float), pts, pts,
                                   np.ones(len(pts)), None, None)  # fmt: skip
        hm._ratio, hm._ratio.frozen = first._ratio, True
    t0 = time.process_time()
    tally = pipe.hit_counts  # the pass tally the counts rule reads (its "free" grid)
    for frame in runs.log_frames(Path(meta["log"]), cfg):
        pts, w = pipe._crop(frame)
        if len(pts):
            hm.update(np.asarray(frame.origin_world, float), pts)
        pipe.workspace.observe(pts)
        if tally is not None:
            tally.add(pts, weights=w, origin=frame.origin_world)
    cpu = time.process_time() - t0
    wspec = pipe.workspace.spec()
    if wspec.shape != spec.shape or not np.allclose(wspec.origin, spec.origin):
        raise SystemExit("the workspace differs from the cached run's")
    timings: dict = {}
    grids, _ = pipe._expert_grids(spec, Timer(timings))
    grids["prior"] = prior
    if "counts" in experts:
        grids["counts"] = counts
    weight = float(meta.get("prior_weight", 1.0))
    mesher = Mesher.from_config(cfg.meshing)
    free = None if tally is None else tally.free(spec)
    fused = mesher.surface_grid(
        fusion.fuse(grids, mask, pipe.rule, experts, prior_weight=weight, free=free), mask
    )
    fused = fusion.order_ties(pipe.rule, fused, grids, mask)
    product = fusion.get_rule("product")
    seed = mesher.surface_grid(
        fusion.fuse(grids, mask, product, ["hilbert", "prior"], prior_weight=1.0), mask
    )
    keep = {k: grids[k] for k in ("hilbert", "mirror") if k in grids}
    if free is not None:
        keep["free"] = free
    return keep, fused, seed, cfg, cpu


def _score(spec, mask, grids, truth, observed, cfg, name):
    run = runs.RunGrids(Path("."), name, spec, grids, mask)
    ev = evaluate_grids(
        run, truth, observed=observed, level=float(cfg.meshing.level),
        mesher=Mesher.from_config(cfg.meshing),
    )  # fmt: skip
    out = {}
    for k, m in ev.report["methods"].items():
        if "surface" in m:
            out[k] = {
                "F": m["surface"]["fscore"], "auc": m["occupancy"]["roc_auc"],
                "cellF": m["cell"]["fscore"], "unseen_recall": m["surface"]["unseen"]["recall"],
                "occ_fp": m["occluded"]["fp_cells"],
                "seen_precision": m["surface"]["seen"]["precision"],
            }  # fmt: skip
    return out


def _levels(spec, mask, grid, truth, cfg, levels: list[float]) -> dict[str, float]:
    from hfrecon.evaluation.metrics import TruthIndex, extract_surface, surface_metrics

    index, mesher = TruthIndex.build(truth), Mesher.from_config(cfg.meshing)
    tau = 3 * spec.resolution
    return {
        f"{lv:g}": surface_metrics(
            extract_surface(grid, spec, mask, lv, mesher), index, tau, spec.resolution
        )["fscore"]
        for lv in levels
    }


def variant(
    cache: Path,
    out: Path,
    dives: list[str],
    overrides: dict,
    quick: bool,
    levels=(),
    save: Path | None = None,
) -> None:
    from hfrecon.types import GridSpec

    dives = dives or sorted(p.stem for p in cache.glob("*.json"))
    results = json.loads(out.read_text()) if out.exists() else {}
    results.setdefault("_overrides", overrides)
    for d in dives:
        if d in results:
            continue
        t0 = time.perf_counter()
        meta = json.loads((cache / f"{d}.json").read_text())
        c = np.load(cache / f"{d}.npz")
        nx, ny, nz = (int(s) for s in c["shape"])
        spec = GridSpec(c["origin"], float(c["resolution"]), (nx, ny, nz))
        mask, observed, prior = c["mask"], c["observed"], c["prior"]
        kept, fused, seed, cfg, cpu = _grids(meta, overrides, spec, mask, prior, c["counts"])
        hil = kept["hilbert"]
        if save is not None:  # the variant's experts, for offline re-fusion (probe.py calib)
            save.mkdir(parents=True, exist_ok=True)
            np.savez_compressed(save / f"{d}.npz", **(kept | {"fused": fused}))  # pyright: ignore[reportArgumentType]
        if not overrides:
            same = np.array_equal(hil, c["hilbert"]), np.array_equal(fused, c["fused"])
            print(f"  {d}: default reproduces the run's hilbert, fused grids: {same}", flush=True)
        truth = Truth.load(Path(meta["truth"]))
        grids = {"hilbert": hil} if quick else {"hilbert": hil, "fused": fused}
        if not overrides:  # the baselines do not depend on the variant: scored with the default
            grids |= {"hit_counts": c["hit_counts"], "hits_mirror": c["hits_mirror"]}
        r = _score(spec, mask, grids, truth, observed, cfg, d)
        if not quick:
            r["seed"] = _score(spec, mask, {"fused": seed}, truth, observed, cfg, d)["fused"]
        if levels:  # Hilbert-only F at other iso-levels (= a readout temperature, same AUC)
            r["hilbert"]["F_at_level"] = _levels(spec, mask, hil, truth, cfg, levels)
        r["update_cpu_s"] = cpu
        results[d] = r
        out.write_text(json.dumps(results, indent=1))
        h = r["hilbert"]
        if quick:
            at = " ".join(f"{k}:{v:.3f}" for k, v in h.get("F_at_level", {}).items())
            print(f"{d}: hilbert F {h['F']:.3f} auc {h['auc']:.3f} {at} "
                  f"({time.perf_counter() - t0:.0f} s)", flush=True)  # fmt: skip
            continue
        f = r["fused"]
        print(f"{d}: hilbert F {h['F']:.3f} auc {h['auc']:.3f} | seed F {r['seed']['F']:.3f} "
              f"auc {r['seed']['auc']:.3f} | fused F {f['F']:.3f} auc {f['auc']:.3f} "
              f"({time.perf_counter() - t0:.0f} s)", flush=True)  # fmt: skip


def table(paths: list[Path]) -> None:
    res = [json.loads(p.read_text()) for p in paths]
    dives = [d for d in res[0] if not d.startswith("_")]
    base = res[0]
    cols = ["hit counts F", "hit counts AUC"] + [
        f"{p.stem} {m} {k}"
        for p in paths
        for m in ("hilbert", "seed", "fused")
        for k in ("F", "AUC")
    ]
    print("| dive | " + " | ".join(cols) + " |")
    print("|---" * (len(cols) + 1) + "|")
    rows = []
    for d in dives:
        hc = base[d].get("hit_counts", {})
        row = [hc.get("F", np.nan), hc.get("auc", np.nan)]
        for r in res:
            x = r.get(d, {})
            for m in ("hilbert", "seed", "fused"):
                row += [x.get(m, {}).get("F", np.nan), x.get(m, {}).get("auc", np.nan)]
        rows.append(row)
        print(f"| {d} | " + " | ".join(f"{v:.3f}" for v in row) + " |")
    print("| mean | " + " | ".join(f"{v:.3f}" for v in np.nanmean(rows, axis=0)) + " |")


def compare(runs_dir: Path, quick: Path, full: Path | None) -> None:
    """Per dive: hit counts and the default run (its *.eval.json) against a variant's
    Hilbert-only scores (`quick`) and, where scored (`full`), its seed's product and fused map;
    `ok` = Hilbert-only >= hit counts on both F and ROC-AUC, and seed's product >= Hilbert-only
    on F."""
    q = json.loads(quick.read_text())
    f = json.loads(full.read_text()) if full is not None and full.exists() else {}
    dives = sorted(p.name for p in runs_dir.iterdir() if p.is_dir())
    head = (
        "| dive | counts F | counts AUC | Hilbert F (default) | AUC | Hilbert F (variant) "
        "| AUC | floors | seed F (variant) | fused F (default) | fused F (variant) "
        "| fused AUC (default) | fused AUC (variant) |"
    )
    print(head)
    print("|---" * head.count(" | ") + "|---|")
    rows, fails = [], []
    for d in dives:
        ev = json.loads(next((runs_dir / d).glob("*.eval.json")).read_text())["methods"]
        c, h0, f0 = ev["hit_counts"], ev["hilbert"], ev["fused"]
        h1 = q.get(d, {}).get("hilbert")
        v = f.get(d, {})
        row = [c["surface"]["fscore"], c["occupancy"]["roc_auc"], h0["surface"]["fscore"],
               h0["occupancy"]["roc_auc"]]  # fmt: skip
        row += [h1["F"], h1["auc"]] if h1 else [np.nan, np.nan]
        ok = "" if not h1 else ("yes" if h1["F"] >= row[0] and h1["auc"] >= row[1] else "**no**")
        seed = v.get("seed", {}).get("F", np.nan)
        if h1 and v and seed < h1["F"]:
            ok += " (seed < Hilbert)"
        if ok != "yes":
            fails.append(d)
        tail = [seed, f0["surface"]["fscore"], v.get("fused", {}).get("F", np.nan),
                f0["occupancy"]["roc_auc"], v.get("fused", {}).get("auc", np.nan)]  # fmt: skip
        rows.append(row + tail)
        cells = [f"{x:.3f}" for x in row] + [ok] + [f"{x:.3f}" for x in tail]
        print(f"| {d} | " + " | ".join(cells) + " |")
    m = np.nanmean(np.array(rows), axis=0)
    cells = [f"{x:.3f}" for x in m[:6]] + [""] + [f"{x:.3f}" for x in m[6:]]
    print("| mean | " + " | ".join(cells) + " |")
    print(f"dives not meeting every floor: {fails or 'none'}")


def main(argv: list[str]) -> None:
    extra: list[str] = []
    if "--" in argv:
        i = argv.index("--")
        argv, extra = argv[:i], argv[i + 1 :]
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("prepare")
    p.add_argument("runs", type=Path)
    p.add_argument("cache", type=Path)
    p.add_argument("dives", nargs="*")
    v = sub.add_parser("variant")
    v.add_argument("cache", type=Path)
    v.add_argument("out", type=Path)
    v.add_argument("--dives", default="")
    v.add_argument("--quick", action="store_true", help="score the Hilbert map only")
    v.add_argument("--levels", default="", help="also Hilbert-only F at these levels: 0.7,0.8")
    v.add_argument("--save", type=Path, default=None, help="write each dive's grids here")
    t = sub.add_parser("table")
    t.add_argument("results", type=Path, nargs="+")
    c = sub.add_parser("compare")
    c.add_argument("runs", type=Path)
    c.add_argument("quick", type=Path)
    c.add_argument("full", type=Path, nargs="?")
    a = ap.parse_args(argv)
    if a.cmd == "prepare":
        prepare(a.runs, a.cache, a.dives)
    elif a.cmd == "variant":
        overrides = {}
        for kv in extra:
            key, val = kv.split("=", 1)
            overrides[key.removeprefix("hilbert.")] = json.loads(val)
        levels = [float(x) for x in a.levels.split(",") if x]
        dives = [d for d in a.dives.split(",") if d]
        variant(a.cache, a.out, dives, overrides, a.quick, levels, a.save)
    elif a.cmd == "compare":
        compare(a.runs, a.quick, a.full)
    else:
        table(a.results)


if __name__ == "__main__":
    main(sys.argv[1:])
