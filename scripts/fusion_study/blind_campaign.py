"""Issue 16 (ninth pass): a campaign for one variant, from the lead's suite campaign.

    python3 -m scripts.fusion_study.blind_campaign OUT.toml "DIVE,DIVE|all" [KEY=VALUE ...]

A copy of /work/main/work/suite-now.toml with this worktree's pipelines/default.toml, `set`
extended by the KEY=VALUEs, and only the named runs (a campaign's `pipelines` are stacked, so one
campaign per variant)."""

from __future__ import annotations

import re
import sys
from pathlib import Path

SUITE = Path("/work/main/work/suite-now.toml")
ROOT = Path(__file__).resolve().parents[2]
BASE = ["output.rerun=false", "output.mcap=false", "output.every=1000000"]


def main(argv: list[str]) -> None:
    out, dives, sets = argv[0], argv[1], argv[2:]
    head, *runs = re.split(r"(?m)^\[\[run\]\]\n", SUITE.read_text())
    old_set = "set = [" + ", ".join(f'"{s}"' for s in BASE) + "]"
    if old_set not in head or '"/work/main/pipelines/default.toml"' not in head:
        raise SystemExit(f"{SUITE}: not the campaign this script expects")
    head = head.replace('"/work/main/pipelines/default.toml"', f'"{ROOT}/pipelines/default.toml"')
    head = head.replace(old_set, "set = [" + ", ".join(f'"{s}"' for s in BASE + sets) + "]")
    names = None if dives == "all" else set(dives.split(","))
    keep = []
    for r in runs:
        m = re.search(r'log = "([^"]+)\.mcap"', r)
        if m and (names is None or m.group(1) in names):
            keep.append("[[run]]\n" + r)
    Path(out).write_text(head + "".join(keep))
    print(out, len(keep), "runs")


if __name__ == "__main__":
    main(sys.argv[1:])
