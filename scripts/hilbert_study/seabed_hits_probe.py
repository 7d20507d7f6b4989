#!/usr/bin/env python3
"""The mirror's seabed estimates on suite dives (issue 16, ninth pass): the map's shell
(`mirror.seabed_height`, the default) against the hits' (`mirror.seabed_from_hits`), each with
`hilbert.seabed_free_*` off and on, from the dive's frames as the pipeline crops them. The true
seabed of the suite is near z = 0 (rough, sd 0.16 m).

    seabed_hits_probe.py DIVE [DIVE ...] [--set hilbert.key=value ...] [--q 0.5,0.3]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench_hilbert import log_frames  # noqa: E402

from hfrecon import mirror  # noqa: E402
from hfrecon.config import load_config  # noqa: E402
from hfrecon.geometry import TargetFrame  # noqa: E402
from hfrecon.mapping import HilbertMap  # noqa: E402

SUITE = Path("/work/main/work/suite-dev")


def main() -> None:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("dives", nargs="+")
    ap.add_argument("--set", dest="overrides", action="append", default=[])
    ap.add_argument("--q", default="0.5")
    a = ap.parse_args()
    for d in a.dives:
        log = SUITE / f"{d}.mcap"
        cfg = load_config([log.with_suffix(".target.toml")], a.overrides)
        t = cfg.target
        target = TargetFrame.from_pose(t.center, t.rpy_deg, t.size)
        frames = log_frames(cfg, log)[0]
        hm = HilbertMap.from_config(cfg.hilbert, seed=cfg.seed)
        for o, p in frames:
            hm.update(o, p)
        shell = mirror.seabed_height(hm, target, cfg.workspace.resolution)
        hits = [mirror.seabed_from_hits(hm, target, float(q)) for q in a.q.split(",")]
        print(d, " ".join(a.overrides) or "default", f"map {shell:+.3f}" if shell is not None
              else "map None", "hits", " ".join("None" if h is None else f"{h:+.3f}" for h in hits),
              flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
