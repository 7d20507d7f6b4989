"""Benchmark `hfrecon process` (issue 6): real-time factor and per-stage seconds of pipelines on a
sample log, every run in this process (so the ratios hold while the machine's load moves).

    nice python3 scripts/bench_process.py    # side pass: hilbert-only, seed, default
    nice python3 scripts/bench_process.py --log sample_logs/tiny.mcap --presets hilbert-only default
    nice python3 scripts/bench_process.py --no-sinks           # no .rrd/.mcap
    nice python3 scripts/bench_process.py --presets default --repeat 2 --profile 25
    nice python3 scripts/bench_process.py --presets default default@output.threads=true --repeat 2

A preset may carry overrides after "@" (comma-separated KEY=VALUE, as `--set`), e.g.
`default@output.threads=true`: the prior run on two threads against the serial default.

--timeline PATH writes, for each preset's last run, every thread's CPU seconds and the run's
wall time split by the stage the pipeline's thread was in, with the cores busy meanwhile
(scripts/run_timeline.py): where a run uses one core.

--cpu reports the per-stage and per-sink seconds as CPU time of the pipeline's thread (use it
on a shared machine; the "sinks" stage stays wall time).
--repeat runs the presets again in this process, alternating A B A B (the first run of a
process pays the imports and, on a fresh checkout, numba's compilation to its cache; later ones
show the warm cost); --best shows each preset's fastest run instead of its last (a shared
machine: the minimum is the run the others disturbed least). --profile N prints the N
functions with the most own time (cProfile) over the last run of each preset.

--baseline-trace REV runs the first preset with the prior's exact-trace ODE evaluation
(`ODENet.forward_with_trace`) of git revision REV (scripts/bench_trace.py), labelled
"PRESET [trace REV]": a before/after of that function in one process, e.g.
`--presets default default --baseline-trace 1ac2f8a`.

--baseline-code REV runs the first preset with REV's versions of every hfrecon file that
differs from this tree (scripts/code_swap.py: swapped in for that run, in this process),
labelled "PRESET [code REV]": a code change's before/after, A B A B, e.g.
`--presets default default --baseline-code df4bfca --repeat 3`.

The baseline is the first preset; "default" is pipelines/default.toml alone. Outputs go to a
temporary folder that is removed at the end.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def bench(log: Path, preset: str, out: Path, sinks_on: bool, profile=None, timeline=None) -> dict:
    """One run of `preset` on `log`: the summary's numbers plus set-up seconds."""
    from hfrecon.config import load_config
    from hfrecon.run import reconstruct

    name, _, sets = preset.partition("@")
    files = [ROOT / "pipelines/default.toml", log.with_suffix(".target.toml")]
    if name != "default":
        files.append(ROOT / "pipelines" / f"{name}.toml")
    cfg = load_config(files, overrides=[s for s in sets.split(",") if s])
    if not sinks_on:  # the pipeline and the final grid files alone
        cfg.output.rerun = cfg.output.mcap = False
    if profile is not None:
        profile.enable()
    try:
        if timeline is not None:
            with timeline.active():
                s = reconstruct(log, cfg, out / name, force=True).summary
        else:
            s = reconstruct(log, cfg, out / name, force=True).summary
    finally:
        if profile is not None:
            profile.disable()
    return dict(
        setup=s["setup_s"],
        imports=s.get("imports_s", 0.0),
        wall=s["wall_s"],
        cpu=s["cpu_s"],
        rtf=s["real_time_factor"],
        rtf_cpu=s["cpu_real_time_factor"],
        prior_runs=s["counts"]["prior_runs"],
        stages=s["timings_s"],
        sinks=s.get("sink_timings_s", {}),
    )


def main() -> None:
    import cProfile
    import pstats
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from code_swap import swapped

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--log", type=Path, default=ROOT / "sample_logs/side_pass.mcap")
    ap.add_argument("--presets", nargs="+", default=["hilbert-only", "seed", "default"])
    ap.add_argument("--no-sinks", action="store_true", help="No .rrd/.mcap (.npz/.ply only).")
    ap.add_argument("--repeat", type=int, default=1, help="Runs per preset (the last is shown).")
    ap.add_argument("--profile", type=int, default=0, help="Print the top N functions.")
    ap.add_argument(
        "--best", action="store_true", help="Show each preset's fastest run (wall), not its last."
    )
    ap.add_argument("--baseline-trace", metavar="REV", help="The first preset with REV's trace.")
    ap.add_argument("--baseline-code", metavar="REV", help="The first preset with REV's code.")
    ap.add_argument(
        "--timeline", type=Path, help="Write each preset's last run's CPU-per-thread timeline."
    )
    ap.add_argument(
        "--cpu", action="store_true", help="Per-stage and per-sink seconds as CPU (thread) time."
    )
    args = ap.parse_args()
    if args.cpu:
        import time

        from hfrecon import pipeline_parts
        from hfrecon.io import sinks

        pipeline_parts.STAGE_CLOCK = sinks.CLOCK = time.thread_time
    results, profiles, walls, timelines = {}, {}, {}, {}
    labels = list(args.presets)
    if args.baseline_trace:
        from bench_trace import reference

        from hfrecon.prior.pointflow import ODENet

        traces = {"new": ODENet.forward_with_trace, "ref": reference(args.baseline_trace)}
        labels[0] = f"{labels[0]} [trace {args.baseline_trace}]"
    swap_files: list[str] = []
    if args.baseline_code:
        from code_swap import changed_files

        swap_files = changed_files(args.baseline_code)
        labels[0] = f"{labels[0]} [code {args.baseline_code}]"
        print(f"swapped in the first preset: {', '.join(swap_files) or 'nothing'}")
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(args.repeat):  # A B A B: the presets see the same load
            for i, (name, p) in enumerate(zip(labels, args.presets, strict=True)):
                prof = cProfile.Profile() if args.profile and k == args.repeat - 1 else None
                if args.baseline_trace:
                    ODENet.forward_with_trace = traces["ref" if i == 0 else "new"]  # pyright: ignore
                rev = args.baseline_code if i == 0 else None
                tl = None
                if args.timeline and k == args.repeat - 1:
                    from run_timeline import Timeline

                    tl = timelines[name] = Timeline()
                with swapped(rev, swap_files):
                    r = bench(args.log, p, Path(tmp) / str(i), not args.no_sinks, prof, tl)
                walls.setdefault(name, []).append(r["wall"])
                if not args.best or name not in results or r["wall"] < results[name]["wall"]:
                    results[name] = r
                profiles[name] = prof
    rows = list(results.items())
    base = rows[0][1]
    print(f"{args.log.name}: log / wall and log / CPU; ratios are wall times vs {rows[0][0]}")
    for name, r in rows:
        stages = sorted(r["stages"].items(), key=lambda kv: -kv[1])
        print(
            f"{name}:\n    prior x{r['prior_runs']}  wall {r['wall']:7.1f} s  RTF {r['rtf']:5.2f}"
            f"  CPU {r['cpu']:7.1f} s  RTF_cpu {r['rtf_cpu']:5.2f}  x{r['wall'] / base['wall']:.2f}"
            f"  set-up {r['setup']:.2f} s"
        )
        print("    stages (s): " + ", ".join(f"{k} {v:.2f}" for k, v in stages))
        print("    wall of every run (s): " + ", ".join(f"{w:.1f}" for w in walls[name]))
        if r["sinks"]:
            print("    sinks (s): " + ", ".join(f"{k} {v:.2f}" for k, v in r["sinks"].items()))
    if timelines:
        text = "\n\n".join(f"--- {name} ---\n{tl.report()}" for name, tl in timelines.items())
        args.timeline.write_text(text + "\n")
        print(f"timeline: {args.timeline}")
    for name, prof in profiles.items():
        if prof is not None:
            print(f"\n--- {name}: top {args.profile} functions by own time ---")
            pstats.Stats(prof).sort_stats("tottime").print_stats(args.profile)


if __name__ == "__main__":
    main()
