"""Benchmark `hfrecon process` (issue 6): real-time factor and per-stage seconds of pipelines on a
sample log, every run in this process (so the ratios hold while the machine's load moves).

    nice python3 scripts/bench_process.py    # side pass: hilbert-only, seed, default
    nice python3 scripts/bench_process.py --log sample_logs/tiny.mcap --presets hilbert-only default
    nice python3 scripts/bench_process.py --no-sinks           # the pipeline alone, no .rrd/.mcap

The baseline is the first preset; "default" is pipelines/default.toml alone. Outputs go to a
temporary folder that is removed at the end.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def bench(log: Path, preset: str, out: Path, sinks_on: bool) -> dict:
    """One run of `preset` on `log`: the RunReport's numbers plus set-up seconds."""
    from hfrecon.commands.process import _sinks
    from hfrecon.config import load_config
    from hfrecon.io.mcap_source import FrameSource
    from hfrecon.io.run_folder import RunPaths
    from hfrecon.io.sinks import CompositeSink, NullSink
    from hfrecon.pipeline import ReconPipeline

    files = [ROOT / "pipelines/default.toml", log.with_suffix(".target.toml")]
    if preset != "default":
        files.append(ROOT / "pipelines" / f"{preset}.toml")
    cfg = load_config(files)
    t0 = time.perf_counter()
    source = FrameSource.from_config(log, cfg.input)
    pipe = ReconPipeline.from_config(cfg)
    setup = time.perf_counter() - t0
    folder = out / preset
    folder.mkdir()
    paths = RunPaths(folder, log.stem)
    if sinks_on:
        sinks = _sinks(cfg, paths, pipe, world_frame="map")
    else:
        sinks = CompositeSink({"null": NullSink()})
    report = pipe.run(source, sinks, log_duration_s=source.duration_s)
    return dict(
        setup=setup,
        wall=report.wall_s,
        cpu=report.cpu_s,
        rtf=report.real_time_factor,
        rtf_cpu=report.cpu_real_time_factor,
        prior_runs=report.counts["prior_runs"],
        stages=report.timings_s,
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--log", type=Path, default=ROOT / "sample_logs/side_pass.mcap")
    ap.add_argument("--presets", nargs="+", default=["hilbert-only", "seed", "default"])
    ap.add_argument("--no-sinks", action="store_true", help="NullSink instead of rrd/mcap/npz.")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        rows = [(p, bench(args.log, p, Path(tmp), not args.no_sinks)) for p in args.presets]
    base = rows[0][1]
    print(f"{args.log.name}: log / wall and log / CPU; ratios are wall times vs {rows[0][0]}")
    for name, r in rows:
        top = sorted(r["stages"].items(), key=lambda kv: -kv[1])[:5]
        print(
            f"{name:>14}: prior x{r['prior_runs']}  wall {r['wall']:7.1f} s  RTF {r['rtf']:5.2f}"
            f"  CPU {r['cpu']:7.1f} s  RTF_cpu {r['rtf_cpu']:5.2f}  x{r['wall'] / base['wall']:.2f}"
            f"  set-up {r['setup']:.1f} s  | " + ", ".join(f"{k} {v:.1f}" for k, v in top)
        )


if __name__ == "__main__":
    main()
