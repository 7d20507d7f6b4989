"""Issue 16 / 18: what the final result's blind-cell prior (`prior.blind_prior`) costs, dive by
dive, from the stage seconds of `hfrecon batch` runs against a baseline suite run.

    python3 -m scripts.fusion_study.blind_cost BASE_RUNS RUNS [RUNS ...]

Per dive (each RUNS folder searched): the cells the flow read (`blind_cells`), the points it
ran at (`blind_evaluated`), the cells lifted (`blind_raised`), the step's CPU seconds
(`prior_blind_cpu`: this thread's, so the machine's load does not count) and the real-time
factor it would leave on the baseline's machine: log duration / (baseline wall + those CPU
seconds), the log duration being the baseline's real-time factor times its wall. A dive not in
RUNS counts unchanged in the suite mean (said so); the mean is over the baseline's dives."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np


def _summary(folder: Path, stem: str) -> dict | None:
    path = folder / stem / f"{stem}.summary.json"
    return json.loads(path.read_text()) if path.exists() else None


def main(argv: list[str]) -> None:
    base, others = Path(argv[0]), [Path(a) for a in argv[1:]]
    print("| dive | cells read | flow points | lifted | CPU s | base wall s | RTF base | RTF est |")
    print("|---|---|---|---|---|---|---|---|")
    rtf_base, rtf_est, cpu, missing = [], [], [], []
    for path in sorted(base.glob("*/*.summary.json")):
        stem = path.parent.name
        b = json.loads(path.read_text())
        wall, rtf = float(b["wall_s"]), float(b["real_time_factor"])
        hit = next((s for o in others if (s := _summary(o, stem)) is not None), None)
        extra = 0.0 if hit is None else float(hit["timings_s"].get("prior_blind_cpu", 0.0))
        rtf_base.append(rtf)
        rtf_est.append(rtf * wall / (wall + extra))
        if hit is None:
            missing.append(stem)
            continue
        cpu.append(extra)
        c = hit["counts"]
        print(
            f"| {stem} | {c.get('blind_cells', 0)} | {c.get('blind_evaluated', 0)} | "
            f"{c.get('blind_raised', 0)} | {extra:.2f} | {wall:.2f} | {rtf:.2f} | "
            f"{rtf_est[-1]:.2f} |"
        )
    print(
        f"\nmean of {len(rtf_base)} dives: RTF {np.mean(rtf_base):.2f} -> {np.mean(rtf_est):.2f}"
        f" (blind-cell CPU s a dive: mean {np.mean(cpu) if cpu else 0:.2f},"
        f" max {max(cpu) if cpu else 0:.2f}, over {len(cpu)} dives)"
    )
    if missing:
        print(f"counted unchanged (not in RUNS): {', '.join(missing)}")


if __name__ == "__main__":
    main(sys.argv[1:])
