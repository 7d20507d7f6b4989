"""Benchmark: hfrecon's frame source against a bare `mcap` iteration over the same messages.

Writes (to a temp dir) a ROS 2 log of N clouds x P points (x, y, z, intensity float32) with /tf
at 5x the cloud rate and /tf_static, then times in the same process
  bare:    mcap.reader.make_reader(f).iter_messages() over every message, no decoding
  hfrecon: open_frames(path) iterated: decoding, non-finite filtering, pose interpolation.
The issue requires hfrecon <= 2x the bare time (ratio printed last).

    python3 scripts/bench_reader.py [--clouds 100] [--points 50000] [--repeat 5]
        [--compression zstd|lz4|none] [--log existing.mcap]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from mcap_factory import write_ros2_log  # noqa: E402

from hfrecon.io.mcap_source import open_frames  # noqa: E402


def make_log(path: Path, clouds: int, points: int, compression: str = "zstd") -> None:
    """A 10 Hz dive with poses at 50 Hz."""
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(points, 3)) * 10
    dt = 100_000_000
    t0 = 1_700_000_000 * 10**9
    cloud_list = [(t0 + (i + 1) * dt, pts) for i in range(clouds)]
    poses = []
    for k in range(5 * (clouds + 2)):
        T = np.eye(4)
        T[:3, 3] = [0.02 * k, 0.0, -5.0]
        poses.append((t0 + k * dt // 5, T))
    write_ros2_log(
        path, cloud_list, poses, pose_source="tf", layout="xyzi", compression=compression
    )


def time_bare(path: Path) -> tuple[float, int]:
    from mcap.reader import make_reader

    t = time.perf_counter()
    n = 0
    with open(path, "rb") as f:
        for _schema, _channel, _msg in make_reader(f).iter_messages():
            n += 1
    return time.perf_counter() - t, n


def time_hfrecon(path: Path) -> tuple[float, int]:
    t = time.perf_counter()
    src = open_frames(path)
    n = sum(1 for _ in src)
    return time.perf_counter() - t, n


def main() -> None:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--clouds", type=int, default=100)
    ap.add_argument("--points", type=int, default=50_000)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--compression", default="zstd", choices=["zstd", "lz4", "none"])
    ap.add_argument("--log", type=Path, help="Time an existing log instead of writing one.")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        path = args.log or Path(d) / "bench.mcap"
        if args.log is None:
            make_log(path, args.clouds, args.points, args.compression)
        mb = path.stat().st_size / 2**20
        bares, runs = [], []
        for _ in range(args.repeat):  # interleaved, best of each: the machine may be shared
            bares.append(time_bare(path)[0])
            runs.append(time_hfrecon(path))
        bare = min(bares)
        ours = min(r[0] for r in runs)
        frames = runs[0][1]
    what = args.log or f"{args.clouds} clouds x {args.points} points, {args.compression}"
    print(f"log: {what}, {mb:.1f} MiB")
    print(f"bare mcap iteration : {bare:.3f} s  {frames / bare:8.1f} clouds/s")
    print(f"hfrecon open_frames : {ours:.3f} s  {frames / ours:8.1f} frames/s ({frames} frames)")
    print(f"ratio hfrecon / bare: {ours / bare:.2f}x (required <= 2.00x)")


if __name__ == "__main__":
    main()
