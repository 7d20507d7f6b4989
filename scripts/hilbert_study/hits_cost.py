#!/usr/bin/env python3
"""The cost of the mirror's hit histogram (issue 16, ninth pass; mapping/seabed_hits.py): the
map's update CPU per frame (which includes `SeabedHits.observe`) and `observe` alone on the same
frames, best of 3 in one process.

    hits_cost.py DIVE [DIVE ...]
"""

import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from bench_hilbert import _warm_up, log_frames

from hfrecon.config import load_config
from hfrecon.mapping import HilbertMap
from hfrecon.mapping.seabed_hits import SeabedHits

for d in sys.argv[1:]:
    log = Path(f"/work/main/work/suite-dev/{d}.mcap")
    cfg = load_config()
    frames = log_frames(cfg, log)[0]
    _warm_up(cfg.hilbert)
    best_u, best_o = 1e9, 1e9
    for _ in range(3):
        hm = HilbertMap.from_config(cfg.hilbert, seed=cfg.seed)
        t0 = time.process_time()
        for o, p in frames:
            hm.update(o, p)
        best_u = min(best_u, time.process_time() - t0)
        sb = SeabedHits()
        t0 = time.process_time()
        for _, p in frames:
            sb.observe(p)
        best_o = min(best_o, time.process_time() - t0)
    n = len(frames)
    print(f"{d}: update (with observe) {1000 * best_u / n:.2f} ms/frame, observe alone "
          f"{1000 * best_o / n:.3f} ms/frame, share {best_o / best_u:.3f}, "
          f"{sb.hits / n:.0f} hits/frame", flush=True)  # fmt: skip
