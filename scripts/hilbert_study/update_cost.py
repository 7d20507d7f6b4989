#!/usr/bin/env python3
"""The Hilbert map's update cost with and without a setting, on one suite dive's frames, in one
process (issue 16, eighth pass): the builds alternate, each `--repeat` times, and the fastest
process-CPU build of each is kept (a shared machine). Prints ms/frame and the ratio.

    update_cost.py LOG [--repeat 3] --set hilbert.key=value [--set ...]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench_hilbert import _warm_up, log_frames  # noqa: E402

from hfrecon.config import load_config  # noqa: E402
from hfrecon.mapping import HilbertMap  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("log", type=Path)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--set", dest="overrides", action="append", default=[])
    a = ap.parse_args()
    cfgs = {"default": load_config(), "variant": load_config(overrides=a.overrides)}
    frames = log_frames(cfgs["default"], a.log)[0]
    for c in cfgs.values():
        _warm_up(c.hilbert)
    best = dict.fromkeys(cfgs, float("inf"))
    for _ in range(a.repeat):
        for k, c in cfgs.items():
            hm = HilbertMap.from_config(c.hilbert, seed=c.seed)
            t0 = time.process_time()
            for o, p in frames:
                hm.update(o, p)
            best[k] = min(best[k], time.process_time() - t0)
    n = len(frames)
    for k, t in best.items():
        print(f"{k}: {1000 * t / n:.2f} ms/frame (cpu, best of {a.repeat}, {n} frames)")
    print(
        f"ratio variant/default: {best['variant'] / best['default']:.3f}  ({' '.join(a.overrides)})"
    )


if __name__ == "__main__":
    main()
