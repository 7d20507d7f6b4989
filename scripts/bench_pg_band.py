"""Benchmark P_g band mode against the dense grid at cell resolution (issue 18), one process.

    nice python3 scripts/bench_pg_band.py RUN.fused.npz [RUN2.fused.npz ...] [--width 0.1]

Inputs: the fused grids of a finished `hfrecon process` run (its target mask, hit counts, target
pose and cell size). The target sub-grid is the target mask's bounding box; the measured points
are the centres of its cells with a hit, the mirrored ones those reflected in the target's x-z
plane; the latent is the prior's encoding of the measured points (the pipeline encodes its
target voxels, close to these). The prior is the shipped one with `process`'s settings, 1 thread.

A dense grid at cell resolution is 1-2 M flow evaluations (~10-20 min a log on one core), so it is
not run whole: its time is the flow's measured cost a cell (a contiguous block of the grid's cells
and a random sample outside the band, in `chunk` batches, as the dense grid evaluates them) times
the cells, and its values are evaluated at random samples of cells, inside the band (the band's
error) and outside it (the coarse grid's error there, and the share of the dense grid's P >= 0.5
cells outside the band). Band mode: `ShapePrior.occupancy_band(grow=False)` on the measured +
mirrored points and the prior's own completion samples (`prior.num_samples` decoded at
`prior.temperature`: the prior's high-density region), timed whole, including its coarse grid.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from hfrecon.config import load_config
from hfrecon.geometry import TargetFrame
from hfrecon.prior import density as D
from hfrecon.prior import pg_adaptive, pg_grid
from hfrecon.prior.shape_prior import ShapePrior
from hfrecon.types import GridSpec
from hfrecon.workspace import coarse_spec

ROOT = Path(__file__).resolve().parents[1]
# --adaptive --band-only: the screen and the finer lattices' tolerance chosen for the band on
# five dives (issue-18-pg-21.md; only the band's cells need 0.01, so fewer blocks are probed)
BAND_SCREEN, BAND_FINE_TOL = 0.015, 0.005
# --check: the a-posteriori check's blocks and tolerance chosen on three dives (issue-18-pg-22.md)
BAND_CHECK_STRIDES, BAND_CHECK_TOL = "6,6,2", 0.003
CFG = load_config([ROOT / "pipelines/default.toml"])


def load_run(path: Path):
    """(target frame, target sub-grid spec, measured world points (N, 3)) of a fused.npz."""
    d = np.load(path)
    mask = d["target_mask"]
    ix = np.argwhere(mask)
    lo, hi = ix.min(0), ix.max(0) + 1
    res = float(d["resolution"])
    nx, ny, nz = (int(n) for n in hi - lo)
    spec = GridSpec(d["origin"] + lo * res, res, (nx, ny, nz))
    sub = tuple(slice(a, b) for a, b in zip(lo, hi, strict=True))
    hit = np.argwhere(d["counts"][sub] > 0)
    seen = spec.origin + hit * res
    target = TargetFrame(np.asarray(d["T_world_target"], float), np.asarray(d["target_size"]))
    return target, spec, seen


def mirrored(target: TargetFrame, world: np.ndarray) -> np.ndarray:
    t = target.to_target(world)
    t[:, 1] *= -1.0
    return target.to_world(t)


def timed(fn):
    """(fn(), CPU seconds of this process): torch runs one thread, so CPU time is the work done,
    whatever else runs on the machine; wall seconds go to WALL."""
    t0, c0 = time.perf_counter(), time.process_time()
    out = fn()
    WALL.append(time.perf_counter() - t0)
    return out, time.process_time() - c0


WALL: list[float] = []


def bench(path: Path, prior: ShapePrior, a: argparse.Namespace) -> dict:
    width, k, seed = a.width, a.k, a.seed
    WALL.clear()
    target, spec, seen = load_run(path)
    rng = np.random.default_rng(seed)
    enc = seen[rng.choice(len(seen), min(len(seen), 4096), replace=False)]
    z = prior.encode(enc, target)
    cal, _ = prior.calibration(z)  # cached, as in the pipeline (prior_sample runs before)
    samples, t_samples = timed(
        lambda: prior.sample(z, a.samples, target, temperature=CFG.prior.temperature)
    )
    focus = (
        samples if a.focus == "samples" else np.concatenate([seen, mirrored(target, seen), samples])
    )
    dense_chunk, prior.chunk = prior.chunk, a.band_chunk or prior.chunk
    band, t_band = timed(
        lambda: prior.occupancy_band(
            z,
            spec,
            target,
            focus,
            coarse_resolution=CFG.fusion.prior_resolution,
            band=width,
            grow=False,
        )
    )
    prior.chunk = dense_chunk
    stats = dict(prior.last_grid_stats)
    x = prior.to_model(spec.centres(), target)
    n = x.shape[0]

    def flow(idx):
        return cal(prior._model_logp(z, x[idx], prior.occupancy_tol))

    # what the band evaluated exactly (focus band minus quiet cells), from the same inputs
    cspec = coarse_spec(spec, CFG.fusion.prior_resolution)
    inband = pg_grid.focus_band(focus, spec.origin, spec.resolution, spec.shape, width).ravel()
    chunk = prior.chunk
    start = int(rng.integers(0, n - chunk))
    block = np.arange(start, start + chunk)
    _, t_block = timed(lambda: flow(block))
    ins = np.flatnonzero(inband)
    outs = np.flatnonzero(~inband)
    si = rng.choice(ins, min(k, len(ins)), replace=False)
    so = rng.choice(outs, min(k, len(outs)), replace=False)
    ref_in = flow(si)
    ref_out, t_out = timed(lambda: flow(so))
    rate = min(t_block / len(block), t_out / len(so))  # the cheaper: dense at its fastest
    t_dense = rate * n
    b = band.ravel().astype(np.float64)
    err_in = float(np.abs(b[si] - ref_in).max())
    err_out = float(np.abs(b[so] - ref_out).max())
    prior.chunk = 1024  # the same cells in other batches: the solver's own batch-to-batch error
    noise = float(np.abs(flow(si) - ref_in).max())
    prior.chunk = dense_chunk
    occ_out = float((ref_out >= 0.5).mean()) * len(outs)  # estimated P >= 0.5 cells outside
    occ_in = float((b[ins] >= 0.5).sum())
    return dict(
        log=path.name.replace(".fused.npz", ""),
        band_wall_s=WALL[1],
        cells=n,
        band_cells=int(inband.sum()),
        evaluated=stats.get("evaluated", 0),
        coarse_cells=int(np.prod(cspec.shape)),
        dense_cpu_s=t_dense,
        band_cpu_s=t_band,
        samples_s=t_samples,
        ratio=t_dense / t_band,
        ratio_with_samples=t_dense / (t_band + t_samples),
        err_in=err_in,
        err_out=err_out,
        noise=noise,
        occ_share=(occ_in + occ_out) / n,
        occ_out_share=occ_out / max(occ_in + occ_out, 1.0),
        ms_per_cell=1e3 * rate,
    )


def field(path: Path, prior: ShapePrior, a: argparse.Namespace) -> None:
    """The P_g field of a run (k uniform random cells: shares of P >= 0.5, >= 0.99, in (0.01,
    0.99)) and, on k band cells, the solver's error at tol x chunk against tol 1e-5 (CPU s)."""
    target, spec, seen = load_run(path)
    rng = np.random.default_rng(a.seed)
    z = prior.encode(seen[rng.choice(len(seen), min(len(seen), 4096), replace=False)], target)
    cal, _ = prior.calibration(z)
    x = prior.to_model(spec.centres(), target)
    idx = np.sort(rng.choice(len(x), a.k, replace=False))
    p = cal(prior._model_logp(z, x[idx], prior.occupancy_tol))
    mid = float(((p > 0.01) & (p < 0.99)).mean())
    hi, top = float((p >= 0.5).mean()), float((p >= 0.99).mean())
    print(f"{path.name}: P>=0.5 {hi:.3f}  P>=0.99 {top:.3f}  0.01<P<0.99 {mid:.3f}", flush=True)
    focus = np.concatenate([seen, mirrored(target, seen)])
    band = pg_grid.focus_band(focus, spec.origin, spec.resolution, spec.shape, a.width)
    idx = np.sort(rng.choice(np.flatnonzero(band.ravel()), a.k, replace=False))

    def run(chunk, tol):
        return timed(
            lambda: cal(
                D.log_density(prior.model, z, x[idx], atol=tol, rtol=tol, chunk=chunk)
                .double()
                .numpy()
            )
        )

    ref, t_ref = run(a.k, 1e-5)
    print(f"  tol 1e-5: {t_ref:.2f} CPU s (reference)", flush=True)
    for tol in (1e-3, 3e-4, 1e-4):
        for chunk in (a.k, 512):
            q, t = run(chunk, tol)
            e = np.abs(q - ref)
            print(
                f"  tol {tol:g} chunk {chunk}: {t:.2f} CPU s, max {e.max():.4f}, "
                f"p99 {np.quantile(e, 0.99):.4f}",
                flush=True,
            )


def chunks(path: Path, prior: ShapePrior, a: argparse.Namespace) -> None:
    """The dense grid's CPU cost a cell at chunk 8192 (the pipeline's) and at --band-chunk, on the
    same cells: a contiguous block of k cells of the grid and k random cells outside the band."""
    target, spec, seen = load_run(path)
    rng = np.random.default_rng(a.seed)
    z = prior.encode(seen[rng.choice(len(seen), min(len(seen), 4096), replace=False)], target)
    cal, _ = prior.calibration(z)
    x = prior.to_model(spec.centres(), target)
    focus = np.concatenate([seen, mirrored(target, seen)])
    band = pg_grid.focus_band(focus, spec.origin, spec.resolution, spec.shape, a.width).ravel()
    start = int(rng.integers(0, len(x) - a.k))
    sets = {
        "block": np.arange(start, start + a.k),
        "outside": np.sort(rng.choice(np.flatnonzero(~band), a.k, replace=False)),
        "band": np.sort(rng.choice(np.flatnonzero(band), a.k, replace=False)),
    }
    for name, idx in sets.items():
        for chunk in (prior.chunk, a.band_chunk or prior.chunk):
            _, t = timed(
                lambda idx=idx, chunk=chunk: D.log_density(
                    prior.model,
                    z,
                    x[idx],
                    atol=prior.occupancy_tol,
                    rtol=prior.occupancy_tol,
                    chunk=chunk,
                )
            )
            print(
                f"{path.name} {name} chunk {chunk}: {1e3 * t / len(idx):.3f} CPU ms a cell",
                flush=True,
            )


def adaptive(path: Path, prior: ShapePrior, a: argparse.Namespace, dense: Path | None) -> dict:
    """`ShapePrior.occupancy_adaptive` against the dense grid at cell resolution: its CPU (best of
    --repeat) against the dense grid's (the flow's CPU a cell, best of --repeat, alternating with
    it: a contiguous block of --k cells and --k random cells, at the pipeline's chunk, times the
    cells); its error over --k random cells of the whole box, with `dense` (the flow's
    log-density at every cell for this run's latent, from --make-dense) over every cell, and
    (--band-error) at every cell of the band (measured + mirrored + --samples completion
    samples, +- --width)."""
    target, spec, seen = load_run(path)
    rng = np.random.default_rng(a.seed)
    z = prior.encode(seen[rng.choice(len(seen), min(len(seen), 4096), replace=False)], target)
    cal, _ = prior.calibration(z)
    x = prior.to_model(spec.centres(), target)
    n = len(x)

    def flow(idx, logp=False):
        lp = prior._model_logp(z, x[idx], prior.occupancy_tol)
        return lp if logp else cal(lp)

    start = int(rng.integers(0, n - a.k))
    block = np.arange(start, start + a.k)
    rand = np.sort(rng.choice(n, a.k, replace=False))
    flow(block[:256])  # warm
    band, t_mask = None, 0.0
    if a.band_only:  # the floor's band: measured + mirrored + the prior's completion samples
        samples = prior.sample(z, a.samples, target, temperature=CFG.prior.temperature)
        focus = np.concatenate([seen, mirrored(target, seen), samples])
        band, t_mask = timed(
            lambda: pg_grid.focus_band(focus, spec.origin, spec.resolution, spec.shape, a.width)
        )
    strides = tuple(int(v) for v in a.strides.split(","))
    opts: dict[str, Any] = dict(
        stride=strides,
        tol=a.tol,
        screen=a.screen,
        spread=a.spread,
        order=a.order,
        axes=a.axes,
        fine_tol=a.fine_tol,
        band=band,
    )
    rates, t_ad, ref = [], [], None
    grid = None
    for _ in range(a.repeat):
        _, tb = timed(lambda: flow(block))
        ref, tr = timed(lambda: flow(rand))
        rates.append(min(tb, tr) / a.k)
        grid, t = timed(lambda: checked_grid(prior, z, spec, target, opts, a))
        t_ad.append(t)
    assert grid is not None and ref is not None
    stats = dict(prior.last_grid_stats)
    g = grid.ravel().astype(np.float64)
    e = np.abs(g[rand] - ref)
    out = dict(
        log=path.name.replace(".fused.npz", ""),
        strides=a.strides,
        tol=a.tol,
        cells=n,
        evaluated=stats["evaluated"],
        lattice=stats["lattice"],
        probes=stats["probes"],
        exact_cells=stats["exact_cells"],
        checks=stats.get("checks", 0),
        check_failed=sum(stats.get("check_failed", [0])),
        by_cells=n / stats["evaluated"],
        ms_per_cell=1e3 * min(rates),
        dense_cpu_s=min(rates) * n,
        adaptive_cpu_s=min(t_ad),
        ratio_cpu=min(rates) * n / min(t_ad),
        band_mask_cpu_s=t_mask,
        err_rand_max=float(e.max()),
        rand_over=int((e > 0.01).sum()),
    )
    if dense is not None:
        d = np.load(dense)
        if not np.array_equal(d["z"], z):
            raise SystemExit(f"{dense}: another latent than this run's")
        ea = np.abs(g - cal(d["logp"].reshape(-1)))
        out |= dict(
            err_all_max=float(ea.max()),
            err_all_p999=float(np.quantile(ea, 0.999)),
            all_over=int((ea > 0.01).sum()),
        )
    if a.band_error or band is not None:
        if band is None:
            samples = prior.sample(z, a.samples, target, temperature=CFG.prior.temperature)
            focus = np.concatenate([seen, mirrored(target, seen), samples])
            band = pg_grid.focus_band(focus, spec.origin, spec.resolution, spec.shape, a.width)
        idx = np.flatnonzero(band.ravel())
        eb = np.abs(g[idx] - cal(band_ref(a.band_ref, z, idx, lambda i: flow(i, logp=True))))
        br = np.sort(rng.choice(idx, min(a.k, len(idx)), replace=False))
        er = np.abs(g[br] - flow(br))  # random band cells, evaluated again in their own batch
        out |= dict(
            band_cells=len(idx),
            by_band=len(idx) / stats["evaluated"],
            err_band_max=float(eb.max()),
            err_band_p999=float(np.quantile(eb, 0.999)),
            band_over=int((eb > 0.01).sum()),
            err_band_rand=float(er.max()),
            err_box_max=out.get("err_all_max", out["err_rand_max"]),
        )
    return out


def checked_grid(prior: ShapePrior, z, spec: GridSpec, target: TargetFrame, opts, a):
    """`prior.occupancy_adaptive(**opts)`, or with --check the same `pg_adaptive.refine` (the
    same log-density, calibration and slope) with the a-posteriori check after."""
    if not a.check:
        return prior.occupancy_adaptive(z, spec, target, **opts)
    cal, _ = prior.calibration(z)
    origin, res = np.asarray(spec.origin, np.float64), float(spec.resolution)

    def logp(ijk: np.ndarray) -> np.ndarray:
        return prior._model_logp(z, prior.to_model(origin + ijk * res, target), prior.occupancy_tol)

    def slope(lp: np.ndarray) -> np.ndarray:
        q = cal(lp)
        return q * (1.0 - q) / cal.width

    levels = [[int(v) for v in lv.split(",")] for lv in a.check_strides.split(";")]
    p, stats = pg_adaptive.refine(logp, cal, slope, spec.shape, **opts, check=(levels, a.check))
    prior.last_grid_stats = stats
    return p.astype(np.float32)


def band_ref(path: Path | None, z: np.ndarray, idx: np.ndarray, logp) -> np.ndarray:
    """The flow's log-density at the band's cells `idx` (flat, sorted), read from `path` where
    it holds them for this latent, else evaluated (and written there)."""
    if path is not None and path.exists():
        d = np.load(path)
        if np.array_equal(d["z"], z) and np.array_equal(d["idx"], idx):
            return d["logp"]
    lp = np.concatenate([logp(idx[i : i + 65536]) for i in range(0, len(idx), 65536)])
    if path is not None:
        np.savez(path, logp=lp, z=z, idx=idx)
    return lp


def dense_grid(path: Path, prior: ShapePrior, out: Path) -> None:
    """The flow's log-density at every cell of a run's target box, for this bench's latent (the
    --dense reference of --adaptive): `logp` (shape), `z`, and its CPU seconds."""
    target, spec, seen = load_run(path)
    rng = np.random.default_rng(0)
    z = prior.encode(seen[rng.choice(len(seen), min(len(seen), 4096), replace=False)], target)
    x = prior.to_model(spec.centres(), target)
    lp = np.empty(len(x))
    t0 = time.process_time()
    for i in range(0, len(x), 65536):
        lp[i : i + 65536] = prior._model_logp(z, x[i : i + 65536], prior.occupancy_tol)
    np.savez(out, logp=lp.reshape(spec.shape), z=z, cpu=time.process_time() - t0)
    print(f"{out}: {len(x)} cells, {time.process_time() - t0:.0f} CPU s", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description="P_g band mode against the dense grid")
    ap.add_argument("runs", nargs="+", type=Path, help="fused.npz files of finished runs")
    ap.add_argument("--width", type=float, default=0.1, help="band half-width, m")
    ap.add_argument("--k", type=int, default=4096, help="sampled cells inside / outside")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--samples", type=int, default=CFG.prior.num_samples, help="completion samples")
    ap.add_argument("--band-chunk", type=int, default=0, help="band's solver chunk (0: prior's)")
    ap.add_argument(
        "--focus", choices=("surface", "samples"), default="surface", help="band: + samples / only"
    )
    ap.add_argument("--field", action="store_true", help="the P_g field and solver error only")
    ap.add_argument("--chunks", action="store_true", help="the flow's cost a cell by chunk only")
    ap.add_argument("--adaptive", action="store_true", help="the lattice + tricubic grid instead")
    pc = CFG.prior
    strides = ",".join(str(v) for v in pc.grid_strides)
    ap.add_argument("--strides", default=strides, help="--adaptive: lattice strides, cells")
    ap.add_argument("--tol", type=float, default=pc.grid_tol, help="--adaptive: grid_tol")
    ap.add_argument("--screen", type=float, default=None, help="--adaptive: grid_screen")
    ap.add_argument("--spread", type=float, default=pc.grid_spread, help="--adaptive: grid_spread")
    ap.add_argument("--order", type=float, default=pc.grid_order, help="--adaptive: grid_order")
    ap.add_argument("--axes", type=float, default=pc.grid_axes, help="--adaptive: grid_axes")
    ap.add_argument("--fine-tol", type=float, default=None, help="--adaptive: grid_fine_tol")
    ap.add_argument(
        "--dense", type=Path, nargs="*", default=None, help="--adaptive: a dense logp file a run"
    )
    ap.add_argument(
        "--make-dense", type=Path, nargs="*", default=None, help="write a dense logp file a run"
    )
    ap.add_argument("--repeat", type=int, default=2, help="--adaptive: best of N (alternating)")
    ap.add_argument("--band-error", action="store_true", help="--adaptive: every band cell too")
    ap.add_argument(
        "--band-only", action="store_true", help="--adaptive: cell resolution in the band only"
    )
    ap.add_argument(
        "--band-ref", type=Path, nargs="*", default=None, help="--adaptive: band logp cache a run"
    )
    ap.add_argument(
        "--check",
        type=float,
        nargs="?",
        const=BAND_CHECK_TOL,
        default=0.0,
        help="--band-only: the a-posteriori check at this tol (P_g; bare: the chosen 0.003)",
    )
    ap.add_argument(
        "--check-strides", default=BAND_CHECK_STRIDES, help="--check: blocks a level, ';' between"
    )
    a = ap.parse_args()
    a.band_refs = a.band_ref
    if a.screen is None:  # the config's, or with --band-only the band's (docs/dev-notes/...-21)
        a.screen = BAND_SCREEN if a.band_only else pc.grid_screen
    if a.fine_tol is None:
        a.fine_tol = BAND_FINE_TOL if a.band_only else pc.grid_fine_tol
    torch.manual_seed(0)
    # the prior's methods run on CFG.prior.threads (1); so must the bench's own flow calls (the
    # dense grid's cost a cell): on torch's default (2 here) they cost up to 2x the CPU a cell
    torch.set_num_threads(max(CFG.prior.threads, 1))
    prior = ShapePrior.from_config(CFG.prior)
    if a.dense is not None and len(a.dense) != len(a.runs):
        raise SystemExit("--dense: one file a run")
    if a.make_dense is not None:
        for p, out in zip(a.runs, a.make_dense, strict=True):
            dense_grid(p, prior, out)
        return
    for i, p in enumerate(a.runs):
        if a.chunks:
            chunks(p, prior, a)
            continue
        if a.field:
            field(p, prior, a)
            continue
        dense = a.dense[i] if a.dense else None
        a.band_ref = a.band_refs[i] if a.band_refs else None
        r = adaptive(p, prior, a, dense) if a.adaptive else bench(p, prior, a)
        if i == 0:
            print("| " + " | ".join(r) + " |")
            print("|" + "---|" * len(r))
        cells = [f"{v:.3g}" if isinstance(v, float) else str(v) for v in r.values()]
        print("| " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    main()
