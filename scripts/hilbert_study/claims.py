#!/usr/bin/env python3
"""The seed's three claims (tests/test_seed_claims.py) on every dive of the development suite.

1. fused unseen-surface recall > Hilbert-only's;
2. fused seen-surface precision >= prior-only's;
3. fused occluded false-positive cells < Hilbert-only's.

Checked for the default pipeline and for the seed's product (pipelines/seed.toml), from the
results of `suite.py variant` (full scoring: Hilbert-only, the seed's product and the default
fused map, per dive) and the prior-only scores of the default runs' `*.eval.json` (P_g does not
depend on the Hilbert map). With `-` for RESULTS, the default pipeline's claims straight from
the `*.eval.json` of a batch run of pipelines/suite-dev.toml. Prints one table per pipeline and
the count of dives where each claim holds.

    claims.py RESULTS.json RUNS_DIR
    claims.py - RUNS_DIR
"""

from __future__ import annotations

import json
import sys
from pathlib import Path


def _from_runs(runs: Path) -> dict:
    """The per-dive scores `suite.py variant` records, read from a batch run's eval reports."""
    out = {}
    for ev_path in sorted(runs.glob("*/*.eval.json")):
        m = json.loads(ev_path.read_text())["methods"]
        out[ev_path.parent.name] = {
            k: {
                "unseen_recall": m[k]["surface"]["unseen"]["recall"],
                "seen_precision": m[k]["surface"]["seen"]["precision"],
                "occ_fp": m[k]["occluded"]["fp_cells"],
            }
            for k in ("fused", "hilbert")
        }
    return out


def main(results: Path | None, runs: Path) -> None:
    res = _from_runs(runs) if results is None else json.loads(results.read_text())
    dives = [d for d in res if not d.startswith("_") and "fused" in res[d]]
    for pipeline in ("fused", "seed"):
        if not any(pipeline in res[d] for d in dives):
            continue
        name = "default" if pipeline == "fused" else "seed's product"
        print(f"\n{name}: claim 1 unseen recall fused > Hilbert | claim 2 seen precision fused"
              " >= prior | claim 3 occluded FP cells fused < Hilbert")  # fmt: skip
        print("| dive | 1: fused | 1: Hilbert | 1 | 2: fused | 2: prior | 2 | 3: fused | "
              "3: Hilbert | 3 |")  # fmt: skip
        print("|---" * 10 + "|")
        held, scored = [0, 0, 0], [d for d in dives if pipeline in res[d]]
        for d in scored:
            f, h = res[d][pipeline], res[d]["hilbert"]
            ev = json.loads(next((runs / d).glob("*.eval.json")).read_text())
            prior = ev["methods"]["prior"]["surface"]["seen"]["precision"]
            ok = (
                f["unseen_recall"] > h["unseen_recall"],
                f["seen_precision"] >= prior,
                f["occ_fp"] < h["occ_fp"],
            )
            held = [a + int(b) for a, b in zip(held, ok, strict=True)]
            mark = ["yes" if o else "**no**" for o in ok]
            print(f"| {d} | {f['unseen_recall']:.3f} | {h['unseen_recall']:.3f} | {mark[0]} | "
                  f"{f['seen_precision']:.3f} | {prior:.3f} | {mark[1]} | {f['occ_fp']} | "
                  f"{h['occ_fp']} | {mark[2]} |")  # fmt: skip
        n = len(scored)
        print(f"holds on: claim 1 {held[0]}/{n}, claim 2 {held[1]}/{n}, claim 3 {held[2]}/{n}")


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    main(None if sys.argv[1] == "-" else Path(sys.argv[1]), Path(sys.argv[2]))
