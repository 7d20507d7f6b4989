"""Issue 16 fusion study: tempered product-of-experts weights fitted by logistic regression.

    nice -n 19 python3 -m scripts.fusion_study.fit RUNS RESULTS [--counts-unseen unknown]

logit P = b + w_h logit P_h + w_m logit P_m + w_g logit P_g + w_c logit P_c over the target
box cells (seabed band left out), labels = the true surface band that `evaluate`'s ROC-AUC uses,
fitted only on the dives of the three aircraft set aside from `train` (T-38, c182, E90). The
log-odds of a calibrated band probability put the 0.6 level too far inside the surface, so the
bias is then shifted by the amount (on a 1-unit lattice) that gives the best mean F on the fit
dives. Both the fit and the shift use the fit dives only; `study table` reports the others
apart (F/ROC-AUC "held")."""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from .dives import FIT_AIRCRAFT, campaign_runs, load_dive, score
from .study import CAMPAIGN, _write, run_score
from .variants import Variant, _logit, build, fused_grid

EXPERTS = ("hilbert", "mirror", "prior", "counts")
CELLS_PER_DIVE = 200_000
SHIFTS = (0.0, 1.0, 2.0, 3.0, 4.0)


def features(dive, v: Variant) -> tuple[np.ndarray, np.ndarray]:
    """(cells, 4) expert log-odds and (cells,) labels over the scored cells of one dive."""
    probe = replace(v, logistic={"bias": 0.0})
    cols = []
    for name in EXPERTS:  # each expert alone through the same grids the variant fuses
        w = {k: float(k == name) for k in EXPERTS} | {"bias": 0.0}
        g = fused_grid(dive, replace(probe, logistic=w))
        cols.append(_logit(g[dive.scored], 1e-3))
    return np.stack(cols, axis=1), dive.occupied[dive.scored]


def main(argv: list[str] | None = None) -> None:
    from sklearn.linear_model import LogisticRegression

    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("runs", type=Path)
    ap.add_argument("results", type=Path)
    ap.add_argument("--counts-unseen", default="free")
    ap.add_argument("--ridge", default="none")
    ap.add_argument("--score-only", action="store_true", help="reuse RESULTS/fits/<name>.json")
    a = ap.parse_args(argv)
    tag = f"logit_fit{'_cu' if a.counts_unseen == 'unknown' else ''}"
    base = Variant(counts_unseen=a.counts_unseen, ridge="none")
    sims = campaign_runs(CAMPAIGN)
    fit = [s for s in sorted(sims) if s.split("-")[0] in FIT_AIRCRAFT]
    name = f"{tag}_{a.ridge}"
    if a.score_only:
        saved = json.loads((a.results / "fits" / f"{name}.json").read_text())
        w = saved["weights"] | {"bias": saved["weights"]["bias"] + saved["shift"]}
        v = replace(base, logistic=w, ridge=a.ridge, note=f"fit on {', '.join(fit)}")
        both = {name: v, name + "_gate": replace(v, prior="gate")}
        run_score(a.runs, a.results, [name, name + "_gate"], None, extra=both)
        return
    dives = {s: load_dive(a.runs / s, sims[s]) for s in fit}
    rng = np.random.default_rng(0)
    X, y = [], []
    for d in dives.values():
        x, lab = features(d, base)
        pick = rng.choice(len(x), min(CELLS_PER_DIVE, len(x)), replace=False)
        X.append(x[pick])
        y.append(lab[pick])
    model = LogisticRegression(C=1.0, max_iter=500).fit(np.concatenate(X), np.concatenate(y))
    w: dict[str, float] = dict(zip(EXPERTS, (float(c) for c in model.coef_[0]), strict=True))
    w["bias"] = float(model.intercept_[0])
    print(f"{tag}: {w}", file=sys.stderr)
    best = None
    for shift in SHIFTS:
        v = replace(base, logistic=w | {"bias": w["bias"] + shift}, ridge=a.ridge)
        f = float(np.mean([score(d, build(d, v))["f"] for d in dives.values()]))
        print(f"  shift {shift:+.0f}: fit-dive F {f:.3f}", file=sys.stderr)
        if best is None or f > best[0]:
            best = (f, shift)
    assert best is not None
    w_best = w | {"bias": w["bias"] + best[1]}
    _write(a.results / "fits" / f"{name}.json", {"weights": w, "shift": best[1],
           "fit_dives": fit, "fit_dive_f": best[0]})  # fmt: skip
    v = replace(base, logistic=w_best, ridge=a.ridge, note=f"fit on {', '.join(fit)}")
    gate = replace(v, prior="gate")
    both = {name: v, name + "_gate": gate}  # twins: the gate variant is scored on 4 dives only
    run_score(a.runs, a.results, [name, name + "_gate"], None, extra=both)


if __name__ == "__main__":
    main()
