"""Benchmark `hfrecon process` (issue 6): real-time factor and per-stage seconds of pipelines on a
sample log, every run in this process (so the ratios hold while the machine's load moves).

    nice python3 scripts/bench_process.py    # side pass: hilbert-only, seed, default
    nice python3 scripts/bench_process.py --log sample_logs/tiny.mcap --presets hilbert-only default
    nice python3 scripts/bench_process.py --no-sinks           # no .rrd/.mcap

The baseline is the first preset; "default" is pipelines/default.toml alone. Outputs go to a
temporary folder that is removed at the end.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def bench(log: Path, preset: str, out: Path, sinks_on: bool) -> dict:
    """One run of `preset` on `log`: the summary's numbers plus set-up seconds."""
    from hfrecon.config import load_config
    from hfrecon.run import reconstruct

    files = [ROOT / "pipelines/default.toml", log.with_suffix(".target.toml")]
    if preset != "default":
        files.append(ROOT / "pipelines" / f"{preset}.toml")
    cfg = load_config(files)
    if not sinks_on:  # the pipeline and the final grid files alone
        cfg.output.rerun = cfg.output.mcap = False
    s = reconstruct(log, cfg, out / preset).summary
    return dict(
        setup=s["setup_s"],
        wall=s["wall_s"],
        cpu=s["cpu_s"],
        rtf=s["real_time_factor"],
        rtf_cpu=s["cpu_real_time_factor"],
        prior_runs=s["counts"]["prior_runs"],
        stages=s["timings_s"],
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--log", type=Path, default=ROOT / "sample_logs/side_pass.mcap")
    ap.add_argument("--presets", nargs="+", default=["hilbert-only", "seed", "default"])
    ap.add_argument("--no-sinks", action="store_true", help="No .rrd/.mcap (.npz/.ply only).")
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
