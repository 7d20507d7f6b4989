#!/usr/bin/env python3
"""Replay each suite dive's cropped hits through the seabed estimate alone (issue 16, twelfth
pass; hfrecon/mapping/seabed_free.py), no Hilbert map: per dive, how many seabed free samples the
preset draws with the eleventh session's rule (the densest layer: `lowest` False) and with this
tree's (the lowest layer) plus overrides, and how many frames draw the very same samples.

    seabed_safe.py CACHE OUT.json [--dives a,b] [-- key=value ...]   (SeabedFree fields)
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from hfrecon.config import PipelineConfig
from hfrecon.evaluation import runs
from hfrecon.mapping import Params
from hfrecon.mapping.seabed_free import BELOW_ABOVE, BELOW_LAYER, BIN, LIMIT, SeabedFree

PRESET = {"seabed_free_per_hit": 1.0, "seabed_free_tile": 1.0}


def _stats(sb: SeabedFree) -> dict:
    z = sb.estimate()
    if z is None:
        return {"z": None}
    b, zi = int(round(sb.band / BIN)), int(np.floor((z + LIMIT) / BIN))
    below, layer = int(sb.hist[: zi - b].sum()), int(sb.hist[zi - b : zi + b + 1].sum())
    above = int(sb.hist[zi + b + 1 :].sum())
    good = sb._sums[:, 1] >= 20 if len(sb._sums) else np.zeros(0, bool)
    # > 1: the lowest-layer test would reject the densest layer (`SeabedFree._estimate`)
    ratio = below / max(BELOW_ABOVE * above, BELOW_LAYER * layer, 1e-9)
    return {"z": z, "below": below, "layer": layer, "above": above, "tiles": int(good.sum()),
            "ratio": ratio}  # fmt: skip


def replay(meta: dict, sets: dict) -> dict:
    from hfrecon.pipeline import ReconPipeline

    cfg = PipelineConfig.model_validate(meta["config"])
    p = Params.from_config(cfg.hilbert, **PRESET)
    base = SeabedFree.from_params(p)
    base.lowest = False  # the eleventh session's rule: the densest layer, whatever lies below
    other = SeabedFree.from_params(p)
    for k, v in sets.items():
        setattr(other, k, v)
    pipe = ReconPipeline.from_config(cfg)
    n_base = n_other = same = seen = 0
    worst = 0.0
    for i, frame in enumerate(runs.log_frames(Path(meta["log"]), cfg)):
        pts, _ = pipe._crop(frame)
        if not len(pts):
            continue
        seen += 1
        o = np.asarray(frame.origin_world, float)
        xs = []
        for sb in (base, other):
            sb.observe(pts)
            x, _ = sb.samples(pts, np.random.default_rng([cfg.seed, i, 2]), o)
            xs.append(x)
        n_base, n_other = n_base + len(xs[0]), n_other + len(xs[1])
        same += int(len(xs[0]) == len(xs[1]) and np.array_equal(xs[0], xs[1]))
        s = _stats(base)
        if s["z"] is not None:
            worst = max(worst, s["ratio"])
    return {"base": n_base, "other": n_other, "frames_same": same, "frames": seen,
            "final": _stats(base), "final_other": _stats(other), "worst_below": worst}  # fmt: skip


def main(argv: list[str]) -> None:
    if "--" in argv:
        i = argv.index("--")
        argv, raw = argv[:i], argv[i + 1 :]
    else:
        raw = []
    ap = argparse.ArgumentParser()
    ap.add_argument("cache", type=Path)
    ap.add_argument("out", type=Path)
    ap.add_argument("--dives", default="")
    a = ap.parse_args(argv)
    sets = {k: json.loads(v) for k, v in (r.split("=", 1) for r in raw)}
    dives = a.dives.split(",") if a.dives else sorted(p.stem for p in a.cache.glob("*.json"))
    res = json.loads(a.out.read_text()) if a.out.exists() else {}
    for d in dives:
        if d in res:
            continue
        t0 = time.perf_counter()
        res[d] = replay(json.loads((a.cache / f"{d}.json").read_text()), sets)
        a.out.write_text(json.dumps(res, indent=1))
        r = res[d]
        print(f"{d}: samples {r['base']} -> {r['other']}, frames same {r['frames_same']}/"
              f"{r['frames']}, the densest layer's test ratio final {r['final'].get('ratio')},"
              f" worst {r['worst_below']:.3f}"
              f" ({time.perf_counter() - t0:.0f} s)", flush=True)  # fmt: skip


if __name__ == "__main__":
    main(sys.argv[1:])
