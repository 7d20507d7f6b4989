#!/usr/bin/env python3
"""The brief's floors on `suite.py variant` outputs (issue 16, eleventh pass): per variant, the
Hilbert-only F / ROC-AUC means and the dives where it is >= hit counts on both, and the screen's
fused means (F, cell F, ROC-AUC, unseen recall, side-pass unseen recall: dives whose name has
neither "orbit" nor "lawnmower", as scripts/suite_floors.py) and the worst fused minus
hits + mirror (F, cell F). BASE.json is the screen with no overrides (it scores the baselines);
several VAR.json files of one variant (halves run side by side) are merged.

    floors_table.py BASE.json VAR.json [VAR2.json ...]
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np


def main(argv: list[str]) -> None:
    base = json.loads(Path(argv[0]).read_text())
    var: dict = {}
    for p in argv[1:]:
        var |= {k: v for k, v in json.loads(Path(p).read_text()).items() if not k.startswith("_")}
    dives = [d for d in base if not d.startswith("_") and d in var]
    side = [d for d in dives if "orbit" not in d and "lawnmower" not in d]
    fails = [
        d
        for d in dives
        if var[d]["hilbert"]["F"] < base[d]["hit_counts"]["F"]
        or var[d]["hilbert"]["auc"] < base[d]["hit_counts"]["auc"]
    ]
    print(f"{len(dives)} dives ({len(side)} side passes)")
    for name, src in (("base", base), ("variant", var)):
        h = [src[d]["hilbert"] for d in dives]
        f = [src[d]["fused"] for d in dives if "fused" in src[d]]
        line = f"{name}: Hilbert-only F {np.mean([x['F'] for x in h]):.4f} AUC "
        line += f"{np.mean([x['auc'] for x in h]):.4f}"
        if len(f) == len(dives):
            m = {k: np.mean([x[k] for x in f]) for k in ("F", "cellF", "auc", "unseen_recall")}
            su = np.mean([src[d]["fused"]["unseen_recall"] for d in side])
            worst = {
                k: min((src[d]["fused"][k] - base[d]["hits_mirror"][k], d) for d in dives)
                for k in ("F", "cellF")
            }
            line += (
                f" | fused F {m['F']:.4f} cell F {m['cellF']:.4f} AUC {m['auc']:.4f} "
                f"unseen {m['unseen_recall']:.4f} side-pass unseen {su:.4f} | worst - (hits + "
                f"mirror): F {worst['F'][0]:+.4f} ({worst['F'][1]}) cell F "
                f"{worst['cellF'][0]:+.4f} ({worst['cellF'][1]})"
            )
        print(line)
    print(f"variant Hilbert-only >= counts on F and AUC: {len(dives) - len(fails)} of {len(dives)}"
          f"; not: {fails or 'none'}")  # fmt: skip


if __name__ == "__main__":
    main(sys.argv[1:])
