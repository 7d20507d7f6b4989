#!/usr/bin/env python3
"""The Hilbert map's update cost with and without a setting, on one suite dive's frames, in one
process (issue 16, eighth pass): the builds alternate, each `--repeat` times, and the fastest
process-CPU build of each is kept (a shared machine). Prints ms/frame and the ratio; with
`--parts`, each build's CPU split by the update's parts (issue 18, twelfth pass): the ray's free
samples, the hit gates, the seabed's estimate and samples, the anchors' insertion, the learning
step (SGD or Bayesian) and the rest (the dataset's arrays), each the fastest build's.

    update_cost.py LOG [--repeat 3] [-p pipelines/bayes-seabed.toml] [--set hilbert.key=value]
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import defaultdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench_hilbert import _warm_up, log_frames  # noqa: E402

from hfrecon.config import load_config  # noqa: E402
from hfrecon.mapping import HilbertMap  # noqa: E402
from hfrecon.mapping import hilbert as H  # noqa: E402
from hfrecon.mapping import hit_support as HS  # noqa: E402
from hfrecon.mapping import seabed_free as SF  # noqa: E402

PARTS = {  # part name: (class, method)
    "free samples": (H.HilbertMap, "_free_samples"),
    "hit support": (HS.HitSupport, "scale"),
    "seabed observe": (SF.SeabedFree, "observe"),
    "seabed samples": (SF.SeabedFree, "samples"),
    "insert": (H.HilbertMap, "_insert"),
    "learn": (H.HilbertMap, "_learn"),
}


def _clock(spent: dict[str, float]) -> None:
    """Wrap each part's method so that its process CPU adds up in `spent`."""
    for name, (cls, attr) in PARTS.items():
        f = getattr(cls, attr)

        def timed(*a, _f=f, _name=name, **k):
            t = time.process_time()
            try:
                return _f(*a, **k)
            finally:
                spent[_name] += time.process_time() - t

        setattr(cls, attr, timed)


def main() -> None:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("log", type=Path)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("-p", "--pipeline", dest="pipelines", action="append", default=[], type=Path)
    ap.add_argument("--set", dest="overrides", action="append", default=[])
    ap.add_argument("--parts", action="store_true", help="Split each build's CPU by part.")
    a = ap.parse_args()
    cfgs = {"default": load_config(), "variant": load_config(a.pipelines, a.overrides)}
    frames = log_frames(cfgs["default"], a.log)[0]
    for c in cfgs.values():
        _warm_up(c.hilbert)
    spent: dict[str, float] = defaultdict(float)
    if a.parts:
        _clock(spent)
    best = dict.fromkeys(cfgs, float("inf"))
    split: dict[str, dict[str, float]] = {}
    for _ in range(a.repeat):
        for k, c in cfgs.items():
            hm = HilbertMap.from_config(c.hilbert, seed=c.seed)
            spent.clear()
            t0 = time.process_time()
            for o, p in frames:
                hm.update(o, p)
            t = time.process_time() - t0
            if t < best[k]:
                best[k], split[k] = t, dict(spent)
    n = len(frames)
    for k, t in best.items():
        print(f"{k}: {1000 * t / n:.2f} ms/frame (cpu, best of {a.repeat}, {n} frames)")
        if a.parts:
            rest = t - sum(split[k].values())
            for name, s in [*split[k].items(), ("rest", rest)]:
                print(f"  {name:15s} {1000 * s / n:6.3f} ms/frame  {s / t:6.1%}")
    what = " ".join([*map(str, a.pipelines), *a.overrides])
    print(f"ratio variant/default: {best['variant'] / best['default']:.3f}  ({what})")


if __name__ == "__main__":
    main()
