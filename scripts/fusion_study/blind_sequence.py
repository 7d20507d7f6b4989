"""Issue 16/18 (ninth pass): does a run with the blind-cell prior slow the runs after it in the
same process? Runs a sequence of (dive, preset) pairs in one process, as a batch worker does,
and prints each run's wall and CPU seconds and its stages (thread CPU time, load-free).

    PYTHONPATH=$PWD python3 -m scripts.fusion_study.blind_sequence \
        ship-port:default c182-stbd-near:blind-prior ship-port:default ...

A dive is a stem in /work/main/work/suite-dev (or a path to an .mcap); a preset is "default"
or a pipelines/<name>.toml stacked after the default, with "@KEY=VALUE,..." overrides."""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
SUITE = Path("/work/main/work/suite-dev")


def run_one(dive: str, preset: str, out: Path) -> dict:
    from hfrecon.config import load_config
    from hfrecon.run import reconstruct

    log = Path(dive) if dive.endswith(".mcap") else SUITE / f"{dive}.mcap"
    name, _, sets = preset.partition("@")
    files = [ROOT / "pipelines/default.toml", log.with_suffix(".target.toml")]
    if name != "default":
        files.append(ROOT / "pipelines" / f"{name}.toml")
    cfg = load_config(files, overrides=[s for s in sets.split(",") if s])
    cfg.output.rerun = cfg.output.mcap = False
    s = reconstruct(log, cfg, out, force=True).summary
    return s


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("runs", nargs="+", help="DIVE:PRESET")
    args = ap.parse_args()
    from hfrecon import pipeline_parts

    pipeline_parts.STAGE_CLOCK = time.thread_time
    with tempfile.TemporaryDirectory() as tmp:
        for i, item in enumerate(args.runs):
            dive, _, preset = item.partition(":")
            s = run_one(dive, preset or "default", Path(tmp) / str(i))
            st = s["timings_s"]
            top = ", ".join(
                f"{k} {v:.2f}" for k, v in sorted(st.items(), key=lambda kv: -kv[1])[:7]
            )
            staged = sum(v for k, v in st.items() if k not in ("sinks", "prior_blind_cpu"))
            print(
                f"{i:2d} {dive:22s} {preset:24s} wall {s['wall_s']:5.2f} cpu {s['cpu_s']:5.2f}"
                f" stages(sum) {staged:5.2f} | {top}",
                flush=True,
            )


if __name__ == "__main__":
    main()
