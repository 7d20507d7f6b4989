"""CI quality gate: compare the eval reports of a folder of runs with tests/quality_floors.toml.

Usage: python3 scripts/check_floors.py [--suggest] FLOORS.toml RUNS_DIR   (exit 1 when any number
is below its floor or above its ceiling, or missing). RUNS_DIR holds one sub-folder per gated
run, each with the `<stem>.eval.json` that `hfrecon evaluate` wrote; the run name is the
sub-folder's name. --suggest prints new `min`/`max` values from the measured numbers (floors
0.03 below, rounded down; ceilings 20 % + 10 above) to paste into FLOORS.toml after a deliberate
method change."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

from hfrecon.config import read_toml
from hfrecon.evaluation import check_floors, lookup

MARGIN = 0.03


def suggest(reports: dict, floors: dict) -> None:
    """Print the min/max tables with values re-derived from the measured reports."""
    for run, bounds in floors.items():
        for kind in ("min", "max"):
            if not bounds.get(kind):
                continue
            print(f"[{run}.{kind}]")
            for key in bounds[kind]:
                value = lookup(reports.get(run) or {}, f"methods.{key}")
                if value is None:
                    print(f"# {key!r}: not measured")
                elif kind == "min":
                    print(f'"{key}" = {math.floor((value - MARGIN) * 100) / 100:.2f}')
                else:
                    print(f'"{key}" = {math.ceil(value * 1.2 + 10)}')
            print()


def main(argv: list[str]) -> int:
    """Print one line per gate and return the exit code."""
    do_suggest = "--suggest" in argv
    argv = [a for a in argv if a != "--suggest"]
    if len(argv) != 2:
        print(__doc__, file=sys.stderr)
        return 2
    floors = read_toml(Path(argv[0]))
    reports = {}
    for path in sorted(Path(argv[1]).glob("*/*.eval.json")):
        reports[path.parent.name] = json.loads(path.read_text())
    if do_suggest:
        suggest(reports, floors)
        return 0
    rows = check_floors(reports, floors)
    width = max((len(r[0]) for r in rows), default=10)
    for key, value, bound, ok in rows:
        shown = "missing" if value is None else f"{value:.4f}"
        print(f"{'ok  ' if ok else 'FAIL'} {key:<{width}} {shown:>10} {bound}")
    failed = sum(not r[3] for r in rows)
    print(f"quality gates: {len(rows) - failed} passed, {failed} failed")
    return 1 if failed or not rows else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
