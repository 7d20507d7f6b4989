"""Benchmark the mirror expert (issue 18): today's query of the mirrored cell centres against the
index flip of the Hilbert grid already queried, on the final Hilbert map of a log, in this process.

    nice python3 scripts/bench_mirror.py                 # side pass
    nice python3 scripts/bench_mirror.py --log LOG.mcap  # its LOG.target.toml beside it
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def best(fn, repeat: int) -> tuple[object, float]:
    """(fn(), the least CPU seconds over `repeat` calls)."""
    out, least = None, float("inf")
    for _ in range(repeat):
        c = time.process_time()
        out = fn()
        least = min(least, time.process_time() - c)
    return out, least


def main() -> None:
    from hfrecon.config import load_config
    from hfrecon.io.mcap_source import FrameSource
    from hfrecon.mirror import Mirror, lattice_flip, reflection
    from hfrecon.pipeline import ReconPipeline

    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--log", type=Path, default=ROOT / "sample_logs/side_pass.mcap")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    cfg = load_config(
        [ROOT / "pipelines/default.toml", args.log.with_suffix(".target.toml")],
        ['fusion.experts=["hilbert", "mirror"]'],
    )
    pipe = ReconPipeline.from_config(cfg)
    pipe.every = 10**9  # no output frames: the map only
    c = time.process_time()
    for frame in FrameSource.from_config(args.log, cfg.input):
        pipe.step(frame)
    t_update = pipe.timings_s.get("hilbert_update", 0.0)
    print(f"{pipe.counts['frames']} frames in {time.process_time() - c:.1f} s CPU")
    mirror = pipe.mirror
    assert isinstance(mirror, Mirror)
    spec, tspec = pipe.workspace.spec(), pipe.workspace.target_spec()
    sl = pipe.workspace.target_slices(spec)
    grid, t_grid = best(lambda: np.asarray(pipe.hilbert.query_grid(spec), np.float32), args.repeat)
    grid = np.asarray(grid, np.float32)
    sym = pipe.symmetry
    old, t_old = best(lambda: mirror(pipe.hilbert, tspec, pipe.target, *sym), args.repeat)
    new, t_new = best(
        lambda: mirror.from_grid(pipe.hilbert, grid, spec, sl, pipe.target, *sym), args.repeat
    )
    old, new = np.asarray(old), np.asarray(new)
    flip = lattice_flip(reflection(pipe.target, *sym), spec)
    print(f"target sub-grid {tspec.shape}, workspace {spec.shape}, lattice flip {flip}")
    print(
        f"mirror: query {t_old:.3f} s CPU, flip {t_new:.3f} s CPU -> x{t_old / t_new:.0f}; "
        f"max |difference| {np.abs(old - new).max():.3g}, bit-identical {np.array_equal(old, new)}"
    )
    print(
        f"the Hilbert query_grid it reuses: {t_grid:.3f} s CPU; the run's Hilbert update "
        f"{t_update:.2f} s wall"
    )


if __name__ == "__main__":
    main()
