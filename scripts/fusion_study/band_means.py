"""Means of `band.py score` results over the suite (issue 16, seventh pass), as a markdown table.

    python3 -m scripts.fusion_study.band_means RUNS RESULTS VARIANT[,VARIANT...]

VARIANT is a results folder name (`smix-x_tp0.25_k10_mw4_pos1_blind1_bf0.3_pr2_ex1_th0.9`). Per
variant: F, cell F and ROC-AUC over the dives it has, unseen recall over the side passes (no
"orbit" / "lawnmower" in the name), and the worst F / cell F gap against the run's hits + mirror
(`methods.hits_mirror` of each dive's eval.json)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np


def main(argv: list[str]) -> None:
    runs, res, names = Path(argv[0]), Path(argv[1]), argv[2].split(",")
    dives = sorted(p.name for p in runs.iterdir() if (p / f"{p.name}.eval.json").exists())
    side = [d for d in dives if "orbit" not in d and "lawnmower" not in d]
    hm = {}
    for d in dives:
        m = json.loads((runs / d / f"{d}.eval.json").read_text())["methods"]["hits_mirror"]
        hm[d] = (m["surface"]["fscore"], m["cell"]["fscore"], m["occupancy"]["roc_auc"],
                 m["surface"]["unseen"]["recall"] or 0.0)  # fmt: skip
    print("| variant | dives | F | cell F | ROC-AUC | side-pass unseen recall | worst F gap | "
          "worst cell F gap |\n|---|---|---|---|---|---|---|---|")  # fmt: skip
    print(f"| hits + mirror | {len(dives)} | {np.mean([hm[d][0] for d in dives]):.4f} | "
          f"{np.mean([hm[d][1] for d in dives]):.4f} | {np.mean([hm[d][2] for d in dives]):.4f} | "
          f"{np.mean([hm[d][3] for d in side]):.4f} | | |")  # fmt: skip
    for v in names:
        rows = {}
        for d in dives:
            f = res / v / f"{d}.json"
            if f.exists():
                rows[d] = json.loads(f.read_text())
        if not rows:
            continue
        ss = [d for d in side if d in rows]
        mean = {k: float(np.mean([r[k] for r in rows.values()])) for k in ("f", "cell_f", "auc")}
        un = float(np.mean([rows[d]["unseen_recall"] for d in ss])) if ss else float("nan")
        gf = min((rows[d]["f"] - hm[d][0], d) for d in rows)
        gc = min((rows[d]["cell_f"] - hm[d][1], d) for d in rows)
        gaps = f"{gf[0]:+.3f} {gf[1]} | {gc[0]:+.3f} {gc[1]}"
        print(f"| `{v}` | {len(rows)} ({len(ss)} side) | {mean['f']:.4f} | {mean['cell_f']:.4f} | "
              f"{mean['auc']:.4f} | {un:.4f} | {gaps} |")  # fmt: skip


if __name__ == "__main__":
    main(sys.argv[1:])
