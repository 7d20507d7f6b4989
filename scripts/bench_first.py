"""A process's first run and the whole command, A B A B in fresh processes (issue 18: a user
runs one process per dive, so the first run of a process is the user's run).

    nice python3 scripts/bench_first.py runs --baseline-code fe85b22 --pairs 4
    nice python3 scripts/bench_first.py cli --baseline-code fe85b22 --pairs 3 --archive /tmp/a
    nice python3 scripts/bench_first.py phases --baseline-code fe85b22 --pairs 3 --archive /tmp/a

`runs`: each pair is two fresh processes, each making one run of the preset (default:
"default", as scripts/bench_process.py names presets) on the log: A with REV's versions of the
hfrecon files this tree changed (scripts/code_swap.py, as `bench_process.py --baseline-code`),
B with this tree's. Printed per process: the first run's wall, set-up and imports (its
summary), the process's wall from its start to that run's end, and the wall of a second run
in the same process (the first run's extra over it reads through the machine's load better
than walls of different processes).

`cli`: `python3 -m hfrecon process LOG --out TMP --force` timed whole, from the start of the
process to its exit, in a `git archive REV` copy of the repository (A, in --archive, made when
missing; its first run is untimed: numba's cache is per source path) and in this tree (B),
alternated. `phases`: the same two commands with their phases stamped (the CLI's import, the
config, the run's imports, set-up, run, the table and the exit: from the last exit handler
to the process's end), alternated. Each pair's ratio B/A and the spread are printed at the
end (`runs`, `cli`).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
HERE = Path(__file__).resolve().parent

# `phases`: the command run by the CLI's own code, its phases stamped (time.time(), so that the
# parent can stamp the process's end); the last stamp is taken in an exit handler
PHASES = r"""
import atexit, json, os, sys, time
stamps = [("start", time.time())]
import hfrecon.cli as cli
stamps.append(("cli_import", time.time()))
import hfrecon.run as run
plain = run.reconstruct
def reconstruct(*a, on_start=None, **k):
    stamps.append(("config", time.time()))
    def started(s):
        stamps.append(("imports", stamps[-1][1] + s.imports_s))
        stamps.append(("setup", time.time()))
        on_start(s)
    r = plain(*a, on_start=started, **k)
    stamps.append(("run", time.time()))
    return r
run.reconstruct = reconstruct
def dump():
    stamps.append(("table", time.time()))
    with open(os.environ["PHASES_OUT"], "w") as f:
        json.dump(stamps, f)
atexit.register(dump)
if hasattr(cli, "exit_now"):
    cli.main()
code = cli.run(sys.argv[1:])  # a main without exit_now: its way out
exec("pass")
sys.exit(code)
"""


def _child(preset: str, rev: str, log: Path) -> None:
    """One fresh process's first run (`rev` "-": this tree); its numbers as JSON on stdout."""
    t0 = time.perf_counter()
    sys.path.insert(0, str(HERE))
    from bench_process import bench
    from code_swap import changed_files, swapped

    rev_or_none = None if rev == "-" else rev
    files = changed_files(rev) if rev_or_none else []
    with tempfile.TemporaryDirectory() as tmp, swapped(rev_or_none, files):
        r = bench(log, preset, Path(tmp), True)
        to_end = time.perf_counter() - t0
        again = bench(log, preset, Path(tmp), True)  # the same process's second run
    keep = {k: r[k] for k in ("wall", "setup", "imports", "cpu")}
    keep |= {"to_end": to_end, "wall2": again["wall"], "setup2": again["setup"]}
    print(json.dumps(keep))
    sys.stdout.flush()
    os._exit(0)


def _first_run(preset: str, rev: str, log: Path) -> dict:
    t0 = time.perf_counter()
    args = [sys.executable, __file__, "_child", preset, rev, str(log)]
    env = dict(os.environ, PYTHONPATH=str(ROOT))  # this tree's hfrecon, not an installed one
    done = subprocess.run(args, capture_output=True, text=True, cwd=ROOT, env=env, check=False)
    wall = time.perf_counter() - t0
    if done.returncode:
        raise SystemExit(done.stderr[-3000:])
    r = json.loads(done.stdout.strip().splitlines()[-1])
    return r | {"process": wall}


def _cli(tree: Path, log: Path) -> float:
    with tempfile.TemporaryDirectory() as tmp:
        args = [sys.executable, "-m", "hfrecon", "process", str(log), "--out", tmp, "--force"]
        env = dict(os.environ, PYTHONPATH=str(tree))
        t0 = time.perf_counter()
        done = subprocess.run(args, cwd=tree, env=env, capture_output=True, text=True)
        wall = time.perf_counter() - t0
    if done.returncode:
        raise SystemExit(done.stderr[-3000:])
    return wall


def _phases(tree: Path, log: Path) -> dict[str, float]:
    """The command's phases in `tree` (s): the CLI's import, the config, the run's imports,
    its set-up, the run, the table, the exit (the last exit handler to the process's end)."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "phases.json"
        env = dict(os.environ, PYTHONPATH=str(tree), PHASES_OUT=str(out))
        args = [sys.executable, "-c", PHASES, "process", str(log), "--out", f"{tmp}/o", "--force"]
        t0 = time.time()
        done = subprocess.run(args, cwd=tree, env=env, capture_output=True, text=True)
        t1 = time.time()
        if done.returncode:
            raise SystemExit(done.stderr[-3000:])
        stamps = json.loads(out.read_text())
    got, last = {}, t0
    for name, t in stamps:
        got[name], last = t - last, t
    return got | {"exit": t1 - last, "total": t1 - t0}


def _archive(rev: str, where: Path) -> Path:
    if not (where / "hfrecon").is_dir():
        where.mkdir(parents=True, exist_ok=True)
        tar = subprocess.run(["git", "archive", rev], cwd=ROOT, capture_output=True, check=True)
        subprocess.run(["tar", "-x", "-C", str(where)], input=tar.stdout, check=True)
    return where


def _spread(name: str, values: list[float]) -> str:
    return (
        f"{name}: mean {statistics.mean(values):.3f}, min {min(values):.3f}, "
        f"max {max(values):.3f} (n={len(values)})"
    )


def main() -> None:
    if len(sys.argv) > 1 and sys.argv[1] == "_child":
        _child(sys.argv[2], sys.argv[3], Path(sys.argv[4]))
        return
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("what", choices=["runs", "cli", "phases"])
    ap.add_argument("--baseline-code", metavar="REV", required=True)
    ap.add_argument("--pairs", type=int, default=3)
    ap.add_argument("--preset", default="default")
    ap.add_argument("--log", type=Path, default=ROOT / "sample_logs/side_pass.mcap")
    ap.add_argument("--archive", type=Path, help="`cli`: the folder of REV's copy (kept).")
    args = ap.parse_args()
    rev = args.baseline_code
    log = args.log.resolve()
    ratios: list[float] = []
    if args.what == "runs":
        print("pair: A (REV) | B (this tree): first run's wall, set-up, imports, to its end;")
        print("      the second run's wall; the first's extra wall over it")
        extra: dict[str, list[float]] = {"A": [], "B": []}
        for k in range(args.pairs):
            a, b = _first_run(args.preset, rev, log), _first_run(args.preset, "-", log)
            ratios.append(b["to_end"] / a["to_end"])
            cells = []
            for side, r in (("A", a), ("B", b)):
                extra[side].append(r["wall"] - r["wall2"])
                cells.append(
                    f"{r['wall']:.2f} {r['setup']:.2f} {r['imports']:.2f} {r['to_end']:.2f}; "
                    f"{r['wall2']:.2f}; {extra[side][-1]:+.2f}"
                )
            print(f"{k + 1}: {cells[0]} | {cells[1]}  B/A to the end x{ratios[-1]:.3f}", flush=True)
        for side, values in extra.items():
            print(_spread(f"{side}'s first-run extra wall (s)", values))
    elif args.what == "phases":
        where = args.archive or Path(tempfile.mkdtemp(prefix=f"hfrecon-{rev}-"))
        tree = _archive(rev, where)
        _cli(tree, log)  # numba's cache for the copy's paths (compiles on a new copy)
        print(f"pair: A (`git archive {rev}` in {tree}) | B (this tree): phases (s)")
        for k in range(args.pairs):
            for side, t in (("A", tree), ("B", ROOT)):
                got = _phases(t, log)
                print(f"{k + 1} {side}: " + " ".join(f"{n} {v:.2f}" for n, v in got.items()))
            sys.stdout.flush()
        return
    else:
        where = args.archive or Path(tempfile.mkdtemp(prefix=f"hfrecon-{rev}-"))
        tree = _archive(rev, where)
        _cli(tree, log)  # numba's cache for the copy's paths (compiles on a new copy)
        print(f"pair: A (`git archive {rev}` in {tree}) | B (this tree): whole command (s)")
        for k in range(args.pairs):
            a, b = _cli(tree, log), _cli(ROOT, log)
            ratios.append(b / a)
            print(f"{k + 1}: {a:.2f} | {b:.2f}  B/A x{ratios[-1]:.3f}", flush=True)
    print(_spread("B/A", ratios))


if __name__ == "__main__":
    main()
