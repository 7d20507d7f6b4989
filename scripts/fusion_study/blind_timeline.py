"""Issue 16/18 (ninth pass): when each dive of an `hfrecon batch -j 2` run was processed and what
the other worker did meanwhile (from each summary.json's mtime and campaign.json's process_s /
evaluate_s), and the dive's CPU seconds outside the blind step.

    python3 -m scripts.fusion_study.blind_timeline RUNS [RUNS ...]"""

from __future__ import annotations

import json
import sys
from pathlib import Path


def windows(runs: Path) -> dict[str, tuple[float, float, float]]:
    """name -> (process start, process end = summary mtime, evaluation end), seconds."""
    out = {}
    for r in json.loads((runs / "campaign.json").read_text())["runs"]:
        end = (runs / r["folder"] / f"{r['name']}.summary.json").stat().st_mtime
        out[r["name"]] = (end - r["process_s"], end, end + r.get("evaluate_s", 0.0))
    return out


def main(argv: list[str]) -> None:
    for runs in map(Path, argv):
        w = windows(runs)
        t0 = min(v[0] for v in w.values())
        totals = [0.0, 0.0, 0.0]
        print(f"{runs}:")
        for name, (a, b, e) in sorted(w.items(), key=lambda kv: kv[1][0]):
            op = sum(max(0.0, min(b, b2) - max(a, a2)) for m, (a2, b2, _) in w.items() if m != name)
            oe = sum(max(0.0, min(b, e2) - max(a, b2)) for m, (_, b2, e2) in w.items() if m != name)
            s = json.loads((runs / name / f"{name}.summary.json").read_text())
            rest = s["cpu_s"] - s["timings_s"].get("prior_blind_cpu", 0.0)
            totals = [totals[0] + op, totals[1] + oe, totals[2] + rest]
            print(f"  {name:26s} start {a - t0:6.1f} process {b - a:5.1f} evaluate {e - b:5.1f}"
                  f"  beside: process {op:4.1f} evaluation {oe:4.1f}"
                  f"  CPU outside the step {rest:5.2f}")  # fmt: skip
        print(f"  sums: beside process {totals[0]:.0f} s, evaluation {totals[1]:.0f} s;"
              f" CPU outside the step {totals[2]:.1f} s")  # fmt: skip


if __name__ == "__main__":
    main(sys.argv[1:])
