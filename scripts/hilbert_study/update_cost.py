#!/usr/bin/env python3
"""The Hilbert map's update cost with and without a setting, on one suite dive's frames, in one
process (issue 16, eighth pass): the builds alternate, each `--repeat` times, and the fastest
process-CPU build of each is kept (a shared machine). Prints ms/frame and the ratio; with
`--parts`, each build's CPU split by the update's parts (issue 18, twelfth pass): the ray's free
samples, the hit gates, the seabed's estimate and samples, the anchors' insertion, the learning
step (SGD or Bayesian) and the rest (the dataset's arrays), each the fastest build's. With
`--former`, the variant is also built with the kernels issue 18's twelfth pass replaced (the
Bayesian step and the hit-support table, kept as the tests' references), its bits checked.

    update_cost.py LOG [--repeat 3] [-p pipelines/bayes-seabed.toml] [--set hilbert.key=value]
        [--parts] [--former]
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import defaultdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(1, str(Path(__file__).resolve().parents[2] / "tests"))  # --former's kernels

from bench_hilbert import _warm_up, log_frames  # noqa: E402

from hfrecon.config import load_config  # noqa: E402
from hfrecon.mapping import HilbertMap  # noqa: E402
from hfrecon.mapping import _bayes as B  # noqa: E402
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


def _build(kind: str, cfg, frames) -> tuple[float, HilbertMap]:
    """One map of `cfg` over the frames: (process CPU, map); "former": the former kernels."""
    new_kernel = B.bayes_hash
    hm = HilbertMap.from_config(cfg.hilbert, seed=cfg.seed)
    if kind == "former":
        from test_hilbert_bayes import former_kernel
        from test_hilbert_speed import _RefSupport

        h = cfg.hilbert
        gate = _RefSupport(h.hit_support, h.hit_support_floor, h.hit_support_cell,
                           h.hit_support_peak)  # fmt: skip
        setattr(hm, "_support", gate)  # noqa: B010 (the former class)
        B.bayes_hash = former_kernel
    try:
        t0 = time.process_time()
        for o, p in frames:
            hm.update(o, p)
        return time.process_time() - t0, hm
    finally:
        B.bayes_hash = new_kernel


def main() -> None:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("log", type=Path)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("-p", "--pipeline", dest="pipelines", action="append", default=[], type=Path)
    ap.add_argument("--set", dest="overrides", action="append", default=[])
    ap.add_argument("--parts", action="store_true", help="Split each build's CPU by part.")
    ap.add_argument("--former", action="store_true", help="Also the variant's former kernels.")
    a = ap.parse_args()
    cfgs = {"default": load_config(), "variant": load_config(a.pipelines, a.overrides)}
    if a.former:
        cfgs["former"] = cfgs["variant"]
    frames = log_frames(cfgs["default"], a.log)[0]
    for k, c in cfgs.items():  # the kernels compiled before any timing
        _warm_up(c.hilbert)
        _build(k, c, frames[:20])
    spent: dict[str, float] = defaultdict(float)
    if a.parts:
        if a.former:
            from test_hilbert_speed import _RefSupport

            PARTS["hit support (former table)"] = (_RefSupport, "scale")
        _clock(spent)
    best = dict.fromkeys(cfgs, float("inf"))
    split: dict[str, dict[str, float]] = {}
    bits: dict[str, bytes] = {}
    for r in range(a.repeat):
        for k, c in cfgs.items() if r % 2 == 0 else reversed(cfgs.items()):
            spent.clear()
            t, hm = _build(k, c, frames)
            if t < best[k]:
                best[k], split[k] = t, dict(spent)
            n = hm.num_anchors
            bits[k] = hm._w[:n].tobytes() + hm._prec[:n].tobytes()
    if a.former:
        assert bits["former"] == bits["variant"], "the former kernels gave other bits"
    n = len(frames)
    for k, t in best.items():
        print(f"{k}: {1000 * t / n:.2f} ms/frame (cpu, best of {a.repeat}, {n} frames)")
        if a.parts:
            rest = t - sum(split[k].values())
            for name, s in [*split[k].items(), ("rest", rest)]:
                print(f"  {name:15s} {1000 * s / n:6.3f} ms/frame  {s / t:6.1%}")
    what = " ".join([*map(str, a.pipelines), *a.overrides])
    print(f"ratio variant/default: {best['variant'] / best['default']:.3f}  ({what})")
    if a.former:
        f = best["former"]
        print(f"ratio former/default: {f / best['default']:.3f}; variant/former: "
              f"{best['variant'] / f:.3f} (the same bits)")  # fmt: skip


if __name__ == "__main__":
    main()
