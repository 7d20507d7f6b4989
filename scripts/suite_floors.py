"""Issue 16's per-dive floors of a finished suite run (each dive's `eval.json`).

    python3 scripts/suite_floors.py RUNS_DIR

Prints the suite means of the fused map and the baselines (surface F, cell F, ROC-AUC, unseen
recall, and unseen recall on the side passes: dives whose name has neither "orbit" nor
"lawnmower"), the dive furthest below hits + mirror in F and in cell F, and the dives where the
Hilbert map alone is below hit counts in F or ROC-AUC."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

USAGE = "usage: python3 scripts/suite_floors.py RUNS_DIR"


def _f(m: dict, k: str) -> float:
    return m[k]["surface"]["fscore"]


def _c(m: dict, k: str) -> float:
    return m[k]["cell"]["fscore"]


def _a(m: dict, k: str) -> float:
    return m[k]["occupancy"]["roc_auc"]


def _u(m: dict, k: str) -> float:
    return m[k]["surface"]["unseen"]["recall"]


def main(argv: list[str]) -> int:
    if len(argv) != 1 or not Path(argv[0]).is_dir():
        print(USAGE, file=sys.stderr)
        return 2
    rows = [
        (p.parent.name, json.loads(p.read_text())["methods"])
        for p in sorted(Path(argv[0]).glob("*/*.eval.json"))
    ]
    if not rows:
        print(f"error: no */*.eval.json under {argv[0]}", file=sys.stderr)
        return 1
    side = [m for n, m in rows if "orbit" not in n and "lawnmower" not in n]
    print(f"{len(rows)} dives, {len(side)} side passes")
    for k in ("fused", "hits_mirror", "hit_counts", "hilbert"):
        ms = [m for _, m in rows]
        print(
            f"{k:12s} F {np.mean([_f(m, k) for m in ms]):.4f}"
            f"  cell F {np.mean([_c(m, k) for m in ms]):.4f}"
            f"  ROC-AUC {np.mean([_a(m, k) for m in ms]):.4f}"
            f"  unseen {np.mean([_u(m, k) for m in ms]):.4f}"
            f"  side-pass unseen {np.mean([_u(m, k) for m in side]):.4f}"
        )
    for name, get in (("F", _f), ("cell F", _c)):
        gap, dive = min((get(m, "fused") - get(m, "hits_mirror"), n) for n, m in rows)
        print(f"worst fused - (hits + mirror), {name}: {gap:+.4f} ({dive})")
    for name, get in (("F", _f), ("ROC-AUC", _a)):
        bad = [n for n, m in rows if get(m, "hilbert") < get(m, "hit_counts")]
        print(f"Hilbert-only >= hit counts, {name}: {len(rows) - len(bad)} of {len(rows)} {bad}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
