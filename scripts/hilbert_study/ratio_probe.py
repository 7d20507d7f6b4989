#!/usr/bin/env python3
"""The hit-ratio tally of `hilbert.hit_ratio` (issue 16, eleventh pass) against the truth: replay
a dive's log through the map with the tally on, then per band of distance from a cell (0.1 m,
the anchor lattice) to the true target surface, the cells with hits, their mean hits, passes and
hit ratio r = h / (h + p), and the share of their hits below each ratio. Cells less than 0.3 m
above the seabed are left out (the seabed's own shell).

    ratio_probe.py CACHE DIVE [DIVE ...] [-- hilbert.key=value ...]
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
from scipy.spatial import KDTree

from hfrecon.config import PipelineConfig
from hfrecon.evaluation import runs
from hfrecon.mapping import HilbertMap
from hfrecon.mapping._cellhash import _LIM
from hfrecon.pipeline import ReconPipeline
from hfrecon.truth import Truth

BANDS = (0.0, 0.1, 0.2, 0.3, 0.5, 1.0, np.inf)
CUTS = (0.05, 0.1, 0.2, 0.3, 0.5)


def probe(cache: Path, dive: str, overrides: dict) -> None:
    meta = json.loads((cache / f"{dive}.json").read_text())
    data = json.loads(json.dumps(meta["config"]))
    data["hilbert"] |= {"hit_ratio": 0.3} | overrides
    cfg = PipelineConfig.model_validate(data)
    hm = HilbertMap.from_config(cfg.hilbert, seed=cfg.seed)
    pipe = ReconPipeline.from_config(cfg, hilbert=hm)
    for frame in runs.log_frames(Path(meta["log"]), cfg):
        pts, _ = pipe._crop(frame)
        if len(pts):
            hm.update(np.asarray(frame.origin_world, float), pts)
    st = hm._ratio.state()
    k, h, p = st["ratio_keys"], st["ratio_hits"], st["ratio_passes"]
    m = (1 << 21) - 1
    ijk = np.stack([(k >> 42) & m, (k >> 21) & m, k & m], axis=1) - _LIM
    centres = (ijk + 0.5) * hm.params.anchor_spacing
    truth = Truth.load(Path(meta["truth"]))
    sel = h > 0
    centres, h, p = centres[sel], h[sel], p[sel]
    dist = KDTree(truth.surface_points).query(centres)[0]
    bed = np.asarray(truth.seabed.vertices)
    zb = bed[KDTree(bed[:, :2]).query(centres[:, :2])[1], 2]
    keep = centres[:, 2] - zb > 0.3
    r = h / (h + p)
    print(f"{dive}: cells with hits, 0.3 m or more above the seabed, by distance to the target")
    head = " | ".join(f"hits r < {c:g}" for c in CUTS)
    print(f"| distance m | cells | hits | mean h | mean p | median r | {head} |")
    print("|---" * (6 + len(CUTS)) + "|---|")
    for lo, hi in zip(BANDS[:-1], BANDS[1:], strict=True):
        s = keep & (dist >= lo) & (dist < hi)
        if not s.any():
            continue
        tot = h[s].sum()
        shares = " | ".join(f"{h[s][r[s] < c].sum() / tot:.3f}" for c in CUTS)
        print(f"| {lo:g}-{hi:g} | {int(s.sum())} | {int(tot)} | {h[s].mean():.2f} | "
              f"{p[s].mean():.1f} | {np.median(r[s]):.3f} | {shares} |")  # fmt: skip


def main(argv: list[str]) -> None:
    extra: list[str] = []
    if "--" in argv:
        i = argv.index("--")
        argv, extra = argv[:i], argv[i + 1 :]
    over = {kv.split("=", 1)[0].removeprefix("hilbert."): json.loads(kv.split("=", 1)[1])
            for kv in extra}  # fmt: skip
    for d in argv[1:]:
        probe(Path(argv[0]), d, over)


if __name__ == "__main__":
    main(sys.argv[1:])
