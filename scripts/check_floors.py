"""CI quality gate: compare the eval reports of a folder of runs with tests/quality_floors.toml.

Usage: python3 scripts/check_floors.py FLOORS.toml RUNS_DIR   (exit 1 when any number is below
its floor or above its ceiling, or missing). RUNS_DIR holds one sub-folder per sample log, each
with the `<stem>.eval.json` that `hfrecon evaluate` wrote; the run name is the sub-folder's name."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from hfrecon.config import read_toml
from hfrecon.evaluation import check_floors


def main(argv: list[str]) -> int:
    """Print one line per gate and return the exit code."""
    if len(argv) != 2:
        print(__doc__, file=sys.stderr)
        return 2
    floors = read_toml(Path(argv[0]))
    reports = {}
    for path in sorted(Path(argv[1]).glob("*/*.eval.json")):
        reports[path.parent.name] = json.loads(path.read_text())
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
