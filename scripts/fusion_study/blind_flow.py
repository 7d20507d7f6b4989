"""Issue 16/18 (ninth pass): what the blind step's flow costs at its cells, by solver and chunk.

Runs the pipeline with the blind preset on a dive, captures the blind step's inputs (the last
prior run's latent, the cells it reads), then times `ShapePrior.occupancy` there (thread CPU
seconds, load-free) for each solver x chunk, and its error against rk4:4 (max / mean |dP_g|,
agreement of the P_g >= 0.9 test), and the completion samples' cost by solver.

    PYTHONPATH=$PWD python3 -m scripts.fusion_study.blind_flow c182-stbd-near \
        --solvers rk4:2 rk4:1 midpoint:2 --chunks 8192 1024 256"""

from __future__ import annotations

import argparse
import copy
import tempfile
import time
from pathlib import Path

import numpy as np

from .blind_sequence import run_one


def capture(dive: str, preset: str) -> dict:
    from hfrecon import fusion_blind

    got: dict = {}
    orig = fusion_blind.band_cells

    def spy(prior, state, grids, mask, spec, target, blind, *, seed, temperature):
        pg, where, stats = orig(prior, state, grids, mask, spec, target, blind, seed=seed,
                                temperature=temperature)  # fmt: skip
        idx = np.flatnonzero(where)
        ijk = np.stack(np.unravel_index(idx, spec.shape), axis=1)
        got.update(prior=prior, latent=state.latent, target=target, seed=seed, temp=temperature,
                   pts=np.asarray(spec.origin) + spec.resolution * ijk, coarse=np.asarray(
                       grids["prior"]).reshape(-1)[idx], blind=blind)  # fmt: skip
        return pg, where, stats

    fusion_blind.band_cells = spy
    try:
        with tempfile.TemporaryDirectory() as tmp:
            run_one(dive, preset, Path(tmp))
    finally:
        fusion_blind.band_cells = orig
    return got


def timed(fn, repeat=2):
    best, out = np.inf, None
    for _ in range(repeat):
        t = time.thread_time()
        out = fn()
        best = min(best, time.thread_time() - t)
    return best, out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("dive")
    ap.add_argument("--preset", default="blind-prior@output.threads=false")
    ap.add_argument("--solvers", nargs="+", default=["rk4:2", "rk4:1"])
    ap.add_argument("--chunks", nargs="+", type=int, default=[8192, 1024])
    ap.add_argument("--samples", type=int, default=4096)
    args = ap.parse_args()
    g = capture(args.dive, args.preset)
    prior, z, target, pts = g["prior"], g["latent"], g["target"], g["pts"]
    print(f"{args.dive}: {len(pts)} cells read; coarse P_g there: "
          f"{np.percentile(g['coarse'], [0, 25, 50, 75]).round(3)}")  # fmt: skip

    def variant(solver, chunk):
        p = copy.copy(prior)
        p.solver = p.occupancy_solver = solver
        p.chunk = chunk
        return p

    ref = variant("rk4:4", 8192).occupancy(z, pts, target)
    for s in args.solvers:
        for c in args.chunks:
            p = variant(s, c)
            sec, pg = timed(lambda p=p: p.occupancy(z, pts, target))
            pg = np.asarray(pg)
            err = np.abs(pg - ref)
            agree = np.mean((pg >= 0.9) == (ref >= 0.9))
            ms = 1e3 * sec / len(pts)
            print(f"  occupancy {s:11s} chunk {c:5d}: {sec:6.3f} s ({ms:.3f} ms a cell)  |dP| max"
                  f" {err.max():.4f} mean {err.mean():.4f}  >=0.9 agree {agree:.4f}")  # fmt: skip
    for s in args.solvers:
        for c in args.chunks:
            p = variant(s, c)
            sec, _ = timed(lambda p=p: p.sample(z, args.samples, target, seed=g["seed"],
                                                temperature=g["temp"]))  # fmt: skip
            print(f"  {args.samples} samples {s:11s} chunk {c:5d}: {sec:6.3f} s")


if __name__ == "__main__":
    main()
