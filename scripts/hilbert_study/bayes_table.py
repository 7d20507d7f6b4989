#!/usr/bin/env python3
"""Per-dive table of a Hilbert-map variant against the SGD map and the simple baselines (issue 16,
tenth pass: the Bayesian optimiser), from `suite.py variant` outputs: BASE.json is the run with
no overrides (it also scores hit counts and hits + mirror), VAR.json the variant's, scored with
`--levels`. `--level L` reads the variant's Hilbert-only F at iso-level L (a readout temperature
T' = T logit(L) / logit(level) with the same ROC-AUC); `--calib CALIB.json SPEC` takes the fused
scores from `probe.py calib` re-fusions (key DIVE@SPEC) instead of the variant's own.

    bayes_table.py BASE.json VAR.json [--level 0.55] [--calib CALIB.json SPEC]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("base", type=Path)
    ap.add_argument("var", type=Path)
    ap.add_argument("--level", default="")
    ap.add_argument("--calib", nargs=2, default=None)
    a = ap.parse_args()
    base, var = json.loads(a.base.read_text()), json.loads(a.var.read_text())
    cal = json.loads(Path(a.calib[0]).read_text()) if a.calib else {}
    dives = [d for d in base if not d.startswith("_") and d in var]
    head = ["counts F/AUC", "hits+mirror F/AUC", "SGD H F/AUC", "var H F/AUC", ">= counts",
            "SGD fused F/cellF/AUC/unseen", "var fused F/cellF/AUC/unseen"]  # fmt: skip
    print("| dive | " + " | ".join(head) + " |")
    print("|---" * (len(head) + 1) + "|")
    rows, ok_base, ok_var = [], 0, 0
    for d in dives:
        b, v = base[d], var[d]
        hc, hm, hb, hv = b["hit_counts"], b["hits_mirror"], b["hilbert"], v["hilbert"]
        fv_h = hv["F_at_level"][a.level] if a.level else hv["F"]
        fb, nan = b["fused"], dict.fromkeys(("F", "cellF", "auc", "unseen_recall"), np.nan)
        fv = v.get("fused", nan)  # a --quick variant scores the Hilbert map only
        if a.calib:
            c = cal[f"{d}@{a.calib[1]}"]
            fv = {"F": c["fused"]["F"], "cellF": c["fused"]["cellF"], "auc": c["fused"]["auc"],
                  "unseen_recall": c["fused"]["unseen_recall"]}  # fmt: skip
        okb = hb["F"] >= hc["F"] and hb["auc"] >= hc["auc"]
        okv = fv_h >= hc["F"] and hv["auc"] >= hc["auc"]
        ok_base, ok_var = ok_base + okb, ok_var + okv
        row = [hc["F"], hc["auc"], hm["F"], hm["auc"], hb["F"], hb["auc"], fv_h, hv["auc"]]
        fus = [fb[k] for k in ("F", "cellF", "auc", "unseen_recall")]
        fus += [fv[k] for k in ("F", "cellF", "auc", "unseen_recall")]
        rows.append(row + fus)
        cells = [f"{row[i]:.3f}/{row[i + 1]:.3f}" for i in range(0, 8, 2)]
        cells += [("yes" if okv else "**no**") + ("" if okb else " (SGD: no)")]
        cells += ["/".join(f"{x:.4f}" for x in fus[:4]), "/".join(f"{x:.4f}" for x in fus[4:])]
        print(f"| {d} | " + " | ".join(cells) + " |")
    m = np.nanmean(np.array(rows), axis=0)
    cells = [f"{m[i]:.3f}/{m[i + 1]:.3f}" for i in range(0, 8, 2)]
    cells += [f"{ok_var}/{len(dives)} (SGD {ok_base})"]
    cells += ["/".join(f"{x:.4f}" for x in m[8:12]), "/".join(f"{x:.4f}" for x in m[12:16])]
    print(f"| mean ({len(dives)}) | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
