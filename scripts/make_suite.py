#!/usr/bin/env python3
"""Make the logs of a campaign file whose runs carry a `simulate` table (pipelines/suite-dev.toml)
with `hfrecon simulate`: the same file, the same seeds -> byte-identical logs.

    scripts/make_suite.py [--fg-root DIR] [--out DIR] [--only a,b] [--primitives] [-j N] [CAMPAIGN]

CAMPAIGN: default pipelines/suite-dev.toml; --out: default its `logs` folder (work/suite-dev/,
git-ignored). Aircraft meshes come from Debian's flightgear-data-ai, never from the repository:

    cd /tmp && apt-get download flightgear-data-ai && dpkg -x flightgear-data-ai_*.deb /tmp/fgdata

then --fg-root /tmp/fgdata (or FGDATA=/tmp/fgdata; the AI/Aircraft folder itself works too).
Every aircraft mesh must be in `train` or `val` of pipelines/flightgear_aircraft.json. Meshes named
like a primitive target of hfrecon/sim/targets.py (ship-hull, box-structure) need no download;
--primitives makes only those dives (what CI can do)."""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import tomllib

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from hfrecon.sim.targets import NAMED_TARGETS  # noqa: E402


def aircraft_root(given: str | None) -> Path | None:
    """The AI/Aircraft folder under a flightgear-data-ai unpacking (or that folder itself)."""
    if not given:
        return None
    lists = json.loads((REPO / "pipelines/flightgear_aircraft.json").read_text())
    for candidate in (Path(given) / lists["root"], Path(given)):
        if candidate.is_dir():
            return candidate
    sys.exit(f"make_suite: {given}: no {lists['root']} folder there (see --help)")


def command(sim: dict, out: Path, fg: Path | None, allowed: set[str]) -> list[str]:
    """The `hfrecon simulate` command line of one run's `simulate` table."""
    sim = dict(sim)
    mesh = sim.pop("mesh")
    if mesh not in NAMED_TARGETS:
        if mesh not in allowed:
            sys.exit(f"make_suite: {mesh}: not in train or val of flightgear_aircraft.json")
        if fg is None:
            sys.exit(f"make_suite: {mesh} needs the FlightGear meshes: pass --fg-root (see --help)")
        mesh = str(fg / mesh)
    argv = [sys.executable, "-m", "hfrecon", "simulate", mesh, "--out", str(out), "--force"]
    for key, value in sim.items():
        flag = "--" + key.replace("_", "-")
        if isinstance(value, bool):
            argv.append(flag if value else "--no-" + key.replace("_", "-"))
        elif isinstance(value, list):
            argv += [flag, *map(str, value)]
        else:
            argv += [flag, str(value)]
    return argv


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("campaign", nargs="?", default=str(REPO / "pipelines/suite-dev.toml"))
    ap.add_argument("--fg-root", default=os.environ.get("FGDATA"), help="flightgear-data-ai root")
    ap.add_argument("--out", help="where the logs go (default: the campaign's `logs` folder)")
    ap.add_argument("--only", help="comma-separated log stems")
    ap.add_argument("--primitives", action="store_true", help="only the primitive-target dives")
    ap.add_argument("-j", "--jobs", type=int, default=2)
    args = ap.parse_args()
    path = Path(args.campaign)
    data = tomllib.loads(path.read_text())
    out = (
        Path(args.out)
        if args.out
        else (path.parent / data.get("campaign", {}).get("logs", ".")).resolve()
    )
    lists = json.loads((REPO / "pipelines/flightgear_aircraft.json").read_text())
    allowed = set(lists["train"]) | set(lists["val"])
    only = set(args.only.split(",")) if args.only else None
    fg = aircraft_root(args.fg_root)
    jobs = []
    for run in data.get("run", []):
        if "simulate" not in run:
            continue
        stem = Path(run["log"]).stem
        if only is not None and stem not in only:
            continue
        if args.primitives and run["simulate"]["mesh"] not in NAMED_TARGETS:
            continue
        jobs.append((stem, command(run["simulate"], out / run["log"], fg, allowed)))
    if not jobs:
        sys.exit("make_suite: no dive selected")
    out.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, PYTHONPATH=str(REPO), OMP_NUM_THREADS="1")

    def make(job):
        stem, argv = job
        t0 = time.perf_counter()
        p = subprocess.run(argv, env=env, capture_output=True, text=True)
        return stem, p.returncode, p.stderr.strip().splitlines()[-1:], time.perf_counter() - t0

    t0, failed = time.perf_counter(), 0
    with ThreadPoolExecutor(max(1, args.jobs)) as pool:
        for stem, rc, err, wall in pool.map(make, jobs):
            why = " ".join(err) if rc else ""
            print(f"{'made' if rc == 0 else 'FAILED'} {stem} in {wall:.1f} s {why}")
            failed += rc != 0
    wall = time.perf_counter() - t0
    print(f"make_suite: {len(jobs) - failed} of {len(jobs)} dives in {out} ({wall:.0f} s)")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
