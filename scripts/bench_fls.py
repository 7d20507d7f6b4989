"""Time per ping of the FLS front end (issue 19): decode a ProjectedSonarImage and turn it into
elevation arcs, against decoding the same ping's PointCloud2, in one process (a ratio, so the
machine's load cancels). Needs a log written by `hfrecon simulate ... --images`.

    OMP_NUM_THREADS=1 python3 scripts/bench_fls.py /tmp/fls/box-port.mcap [--repeat 3]

The front end is timed as configured by default and with `sonar.free_no_return` (free rays of
the beams without a return); the map's share of the work is in the runs' summaries
(scripts/fls_compare.py).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from hfrecon.config import SonarConfig
from hfrecon.io.fls_frontend import FlsFrontEnd
from hfrecon.io.mcap_log import open_log
from hfrecon.io.pointcloud2 import decode_pointcloud2
from hfrecon.io.sonar_image import decode_projected_sonar_image


def main() -> None:
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n")[0])
    ap.add_argument("log")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--image-topic", default="/sonar/image")
    ap.add_argument("--points-topic", default="/sonar/points")
    a = ap.parse_args()
    log = open_log(a.log)
    images, clouds = [], []
    for topic, _t, data in log.messages([a.image_topic, a.points_topic]):
        (images if topic == a.image_topic else clouds).append(bytes(data))
    fe = FlsFrontEnd.from_config(SonarConfig())
    fe_free = FlsFrontEnd.from_config(SonarConfig(free_no_return=True))
    first = decode_projected_sonar_image(images[0])
    best = {"decode image": np.inf, "front end": np.inf, "+ free rays": np.inf}
    best["decode cloud"] = np.inf
    for _ in range(a.repeat):
        t0 = time.perf_counter()
        decoded = [decode_projected_sonar_image(b) for b in images]
        t1 = time.perf_counter()
        for img in decoded:
            fe.arcs(img)
        t2 = time.perf_counter()
        for img in decoded:
            fe_free.arcs(img)
        tf = time.perf_counter()
        for b in clouds:
            decode_pointcloud2(b)
        t3 = time.perf_counter()
        best["decode image"] = min(best["decode image"], (t1 - t0) / len(images))
        best["front end"] = min(best["front end"], (t2 - t1) / len(images))
        best["+ free rays"] = min(best["+ free rays"], (tf - t2) / len(images))
        best["decode cloud"] = min(best["decode cloud"], (t3 - tf) / len(clouds))
    print(
        f"{len(images)} pings of {first.beams} beams x {first.bins} bins ({first.intensity.dtype})"
    )
    base = best["decode cloud"]
    for k, v in best.items():
        print(f"{k:13s} {1e3 * v:7.2f} ms/ping  ({v / base:5.1f}x the cloud decode)")


if __name__ == "__main__":
    main()
