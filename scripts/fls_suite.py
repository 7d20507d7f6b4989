#!/usr/bin/env python3
"""Make a campaign's dives again with FLS images beside the clouds (issue 19), into a folder of
your own: the same `hfrecon simulate` command lines as scripts/make_suite.py (same tables, same
seeds: the clouds are byte for byte the suite's), plus `--images`.

    scripts/fls_suite.py --fg-root DIR --out work/fls-suite [--only a,b] [CAMPAIGN]

Then `hfrecon batch` the campaign on the clouds and on the images (`--set
input.points_topic=/sonar/image`) and compare with scripts/fls_compare.py (docs/fls.md).
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import tomllib

REPO = Path(__file__).resolve().parents[1]


def _make_suite():
    spec = importlib.util.spec_from_file_location("make_suite", REPO / "scripts/make_suite.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("campaign", nargs="?", default=str(REPO / "pipelines/suite-dev.toml"))
    ap.add_argument("--fg-root", default=os.environ.get("FGDATA"), help="flightgear-data-ai root")
    ap.add_argument("--out", required=True, help="where the logs go (not the suite's folder)")
    ap.add_argument("--only", help="comma-separated log stems")
    ap.add_argument("--skip-existing", action="store_true", help="keep logs already made")
    args = ap.parse_args()
    ms = _make_suite()
    data = tomllib.loads(Path(args.campaign).read_text())
    lists = json.loads((REPO / "pipelines/flightgear_aircraft.json").read_text())
    allowed = set(lists["train"]) | set(lists["val"])
    fg = ms.aircraft_root(args.fg_root)
    out = Path(args.out).resolve()
    only = set(args.only.split(",")) if args.only else None
    out.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, PYTHONPATH=str(REPO), OMP_NUM_THREADS="1")
    failed = made = 0
    for run in data.get("run", []):
        stem = Path(run["log"]).stem
        if "simulate" not in run or (only is not None and stem not in only):
            continue
        if args.skip_existing and (out / run["log"]).is_file():
            continue
        argv = [*ms.command(run["simulate"], out / run["log"], fg, allowed), "--images"]
        t0 = time.perf_counter()
        p = subprocess.run(argv, env=env, capture_output=True, text=True)
        wall = time.perf_counter() - t0
        why = " ".join(p.stderr.strip().splitlines()[-1:]) if p.returncode else ""
        said = "made" if p.returncode == 0 else "FAILED"
        print(f"{said} {stem} in {wall:.1f} s {why}", flush=True)
        failed += p.returncode != 0
        made += p.returncode == 0
    print(f"fls_suite: {made} dive(s) made in {out}, {failed} failed")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
