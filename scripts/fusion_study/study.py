"""Issue 16 fusion study: score fused-map variants offline on the development suite.

    export PYTHONPATH=$PWD OMP_NUM_THREADS=1
    nice -n 19 python3 -m scripts.fusion_study.study score RUNS RESULTS [--variants a,b]
    python3 -m scripts.fusion_study.study table RESULTS [--variants a,b] > table.md

RUNS: a copy of `hfrecon batch pipelines/suite-dev.toml -p pipelines/counts.toml` output (each
run's npz holds hilbert, prior, mirror, counts). RESULTS/<variant>/<dive>.json, one per score, so
a rerun scores only what is missing. Baselines (hit counts, hits + mirror) are read from each
run's own eval.json (`hfrecon evaluate` wrote them from the log)."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from .dives import FIT_AIRCRAFT, campaign_runs, load_dive, score
from .variants import VARIANTS, Variant, build

CAMPAIGN = Path(__file__).resolve().parents[2] / "pipelines" / "suite-dev.toml"
KEYS = ("f", "cell_f", "auc", "unseen_recall")


def _write(path: Path, data: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(data, indent=1, sort_keys=True))
    tmp.replace(path)


def run_score(runs: Path, results: Path, names: list[str], dives: list[str] | None,
              extra: dict[str, Variant] | None = None, log: bool = False) -> None:  # fmt: skip
    from .levers import LEVERS, attach_log

    sims = campaign_runs(CAMPAIGN)
    variants = VARIANTS | LEVERS | (extra or {})
    for stem in dives or sorted(sims):
        if not (runs / stem / f"{stem}.eval.json").exists():
            continue  # not finished yet
        todo = [n for n in names if not (results / n / f"{stem}.json").exists()]
        if not todo:
            continue
        t0 = time.perf_counter()
        dive = load_dive(runs / stem, sims[stem])
        if log or any(variants[n].mirror_half for n in todo):
            attach_log(dive, runs / stem, results)
        stops = sorted({float((variants[n].passes or variants[n].pass_floor)[0]) for n in todo
                        if variants[n].passes or variants[n].pass_floor})  # fmt: skip
        if stops:
            from .passes import attach_passes

            dive.passes = {s: attach_passes(dive, runs / stem, results, s) for s in stops}
        print(f"{stem}: loaded in {time.perf_counter() - t0:.1f} s", file=sys.stderr)
        for n in todo:
            t0 = time.perf_counter()
            twin = None if dive.observed is not None else _twin(n, variants, dive.kind)
            if twin is not None and (results / twin / f"{stem}.json").exists():
                # the gate only changes the prior's weight on non-aircraft dives: same grid
                _write(results / n / f"{stem}.json", load(results, twin)[stem])
                continue
            v = variants[n]
            scored = dive if not v.min_faces else replace_mesher(dive, v.min_faces)
            s = score(scored, build(dive, v))
            s |= {"kind": dive.kind, "trajectory": dive.trajectory, "fit": dive.fit}
            _write(results / n / f"{stem}.json", s)
            print(f"  {n}: F {s['f']:.3f} cell {s['cell_f']:.3f} AUC {s['auc']:.3f} "
                  f"unseen {s['unseen_recall']:.3f} ({time.perf_counter() - t0:.1f} s)",
                  file=sys.stderr)  # fmt: skip


def replace_mesher(dive, min_faces: int):
    """The dive scored with meshing.min_component_faces = min_faces."""
    from dataclasses import replace

    return replace(dive, mesher=replace(dive.mesher, min_component_faces=int(min_faces)))


def _twin(name: str, variants: dict[str, Variant], kind: str) -> str | None:
    """On an aircraft dive a "gate" variant is its prior-weight-1 twin, and vice versa."""
    from dataclasses import replace

    v = variants[name]
    if kind != "aircraft" or v.prior not in ("1", "gate"):
        return None
    other = replace(v, prior="1" if v.prior == "gate" else "gate", note="")
    return next((k for k, w in variants.items() if replace(w, note="") == other), None)


def baselines(runs: Path, results: Path) -> None:
    """hit counts and hits + mirror from each run's eval.json, as two more 'variants'."""
    sims = campaign_runs(CAMPAIGN)
    for stem, sim in sims.items():
        if not (runs / stem / f"{stem}.eval.json").exists():
            continue  # not evaluated yet (a run in progress): a rerun adds it
        ev = json.loads((runs / stem / f"{stem}.eval.json").read_text())["methods"]
        pairs = (("hit_counts", "hit_counts"), ("hits_mirror", "hits_mirror"), ("run", "fused"))
        for name, key in pairs:  # "run": the run's own fused map, as evaluate scored it
            m = ev[key]
            s = {
                "f": m["surface"]["fscore"], "cell_f": m["cell"]["fscore"],
                "auc": m["occupancy"]["roc_auc"],
                "unseen_recall": m["surface"]["unseen"]["recall"] or 0.0,
                "seen_f": m["surface"]["seen"]["fscore"] or 0.0,
                "unseen_f": m["surface"]["unseen"]["fscore"] or 0.0,
                "kind": "ship" if stem.startswith("ship") else "box" if stem.startswith("box")
                else "aircraft",
                "trajectory": sim.get("trajectory"), "fit": stem.split("-")[0] in FIT_AIRCRAFT,
                "precision": m["surface"]["precision"] or 0.0,
            }  # fmt: skip
            if key == "fused":
                s["occluded_fp"] = float(m["occluded"]["fp_cells"])
            _write(results / name / f"{stem}.json", s)


def load(results: Path, name: str) -> dict[str, dict]:
    return {p.stem: json.loads(p.read_text()) for p in sorted((results / name).glob("*.json"))}


def summary(results: Path, name: str, ref: dict[str, dict]) -> dict[str, float | str]:
    """Means, worst, the floors' margins against hits + mirror, on all dives and the subsets."""
    rows = load(results, name)
    common = [d for d in rows if d in ref]
    out: dict[str, float | str] = {"dives": len(rows)}
    for k in KEYS:
        v = np.array([rows[d][k] for d in rows])
        out[f"{k}_mean"], out[f"{k}_worst"] = float(v.mean()), float(v.min())
    fps = [rows[d]["occluded_fp"] for d in rows if "occluded_fp" in rows[d]]
    out["occluded_fp_mean"] = float(np.mean(fps)) if len(fps) == len(rows) else float("nan")
    side = [rows[d]["unseen_recall"] for d in rows if rows[d]["trajectory"] == "side-pass"]
    air = [d for d in rows if rows[d]["kind"] == "aircraft"]
    side_air = [rows[d]["unseen_recall"] for d in air if rows[d]["trajectory"] == "side-pass"]
    out["side_unseen_mean"] = float(np.mean(side)) if side else float("nan")
    out["side_air_unseen_mean"] = float(np.mean(side_air)) if side_air else float("nan")
    for k in ("f", "cell_f"):
        gaps = {d: rows[d][k] - ref[d][k] for d in common}
        worst = min(gaps, key=lambda d: gaps[d]) if gaps else ""
        out[f"{k}_gap_worst"] = gaps[worst] if gaps else float("nan")
        out[f"{k}_gap_worst_dive"] = worst
        out[f"{k}_below_001"] = sum(g < -0.01 for g in gaps.values())
    for part, pick in (("fit", True), ("held", False)):
        sub = [d for d in rows if rows[d]["fit"] == pick]
        out[f"f_{part}"] = float(np.mean([rows[d]["f"] for d in sub])) if sub else float("nan")
        out[f"auc_{part}"] = float(np.mean([rows[d]["auc"] for d in sub])) if sub else float("nan")
    return out


def table(results: Path, names: list[str]) -> str:
    ref = load(results, "hits_mirror")
    cols = ["variant", "dives", "F mean", "F worst", "F gap worst (dive)", "F dives < -0.01",
            "cell F mean", "cell F gap worst (dive)", "cell F dives < -0.01", "ROC-AUC mean",
            "ROC-AUC worst", "unseen recall mean", "side-pass unseen recall",
            "side-pass aircraft", "occluded FP"]  # fmt: skip
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for n in names:
        s = summary(results, n, ref)
        lines.append(
            f"| {n} | {s['dives']} | {s['f_mean']:.3f} | {s['f_worst']:.3f} "
            f"| {s['f_gap_worst']:+.3f} ({s['f_gap_worst_dive']}) | {s['f_below_001']} "
            f"| {s['cell_f_mean']:.3f} "
            f"| {s['cell_f_gap_worst']:+.3f} ({s['cell_f_gap_worst_dive']}) "
            f"| {s['cell_f_below_001']} | {s['auc_mean']:.3f} | {s['auc_worst']:.3f} "
            f"| {s['unseen_recall_mean']:.3f} | {s['side_unseen_mean']:.3f} "
            f"| {s['side_air_unseen_mean']:.3f} | {s['occluded_fp_mean']:.0f} |"
        )
    return "\n".join(lines)


def per_dive(results: Path, names: list[str], key: str) -> str:
    data = {n: load(results, n) for n in names}
    dives = sorted(set().union(*(d.keys() for d in data.values())))
    lines = ["| dive | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
    for d in dives:
        cells = [f"{data[n][d][key]:.3f}" if d in data[n] else "" for n in names]
        lines.append(f"| {d} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("cmd", choices=("score", "baselines", "table", "per-dive"))
    ap.add_argument("paths", nargs="+", type=Path)
    ap.add_argument("--variants", default=",".join(VARIANTS))
    ap.add_argument("--dives", default="")
    ap.add_argument("--key", default="f")
    ap.add_argument("--log", action="store_true", help="replay the logs: occluded FP cells")
    a = ap.parse_args(argv)
    names = [n for n in a.variants.split(",") if n]
    if a.cmd == "score":
        dives = [d for d in a.dives.split(",") if d] or None
        run_score(a.paths[0], a.paths[1], names, dives, log=a.log)
    elif a.cmd == "baselines":
        baselines(a.paths[0], a.paths[1])
    elif a.cmd == "table":
        print(table(a.paths[0], names))
    else:
        print(per_dive(a.paths[0], names, a.key))


if __name__ == "__main__":
    main()
