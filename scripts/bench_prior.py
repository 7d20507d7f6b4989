"""Benchmark the shape prior's P_g grid (issue 5): sparse fast path vs dense, tolerance, dtype.

    nice python3 scripts/bench_prior.py                # small + airplane-size, 64^3
    nice python3 scripts/bench_prior.py --quick        # 32^3, fewer checks
    nice python3 scripts/bench_prior.py --weights hfrecon/prior/weights/aircraft.pt

Every prior is built with the settings `hfrecon process` runs (pipelines/default.toml's [prior]
section, i.e. the config's defaults); a sweep changes one of them at a time. `threads` is left to
this script (--threads), so the thread sweep measures what it says.

Models: "small" = the pf_small fixture weights (zdim 16, dims 32-32, MBN; non-trivial flow);
"airplane" = PointFlow's airplane size (zdim 128, dims 512-512-512, MBN, latent flow), random
PointFlow-style init (timing only). Every comparison is run in this process on this machine, so
ratios are meaningful even when the absolute numbers move with the machine's load.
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
from hfrecon.prior import pg_grid
from hfrecon.prior.checkpoint import save_prior_weights
from hfrecon.prior.pointflow import PointFlowModel
from hfrecon.prior.shape_prior import ShapePrior, settings
from hfrecon.types import GridSpec

ROOT = Path(__file__).resolve().parents[1]
PROCESS = load_config([ROOT / "pipelines/default.toml"]).prior  # what `process` runs
FG_ROOTS = [  # where the FlightGear meshes are unpacked on the machines this ran on
    Path("/tmp/fg/data/usr/share/games/flightgear/AI/Aircraft"),
    Path("/work/data/fg/usr/share/games/flightgear/AI/Aircraft"),
]
TARGET = TargetFrame.from_pose((5.0, -3.0, -20.0), (0.0, 0.0, 30.0), (10.0, 8.0, 3.0))


def box_grid(target: TargetFrame, n: int) -> GridSpec:
    """An n^3 world grid over the target box's axis-aligned bounds (cubic cells)."""
    c = target.corners_world()
    lo, hi = c.min(0), c.max(0)
    h = float((hi - lo).max()) / n
    return GridSpec(origin=lo + h / 2, resolution=h, shape=(n, n, n))


def make_prior(kind: str, tmp: Path, dtype: str, weights: str | None = None, **kw) -> ShapePrior:
    """The prior with `process`'s settings, changed by `kw` (threads: this script's)."""
    kw = settings(PROCESS) | {"threads": 0} | kw
    if weights:
        return ShapePrior.load(weights, dtype=dtype, **kw)
    torch.manual_seed(0)
    if kind == "small":
        model = PointFlowModel(zdim=16, dims=(32, 32)).double()
        sd = torch.load(ROOT / "tests/data/pointflow/pf_small_state_dict.pt", weights_only=True)
        model.load_state_dict(sd)
        std, centre = 0.1, np.array([0.35, 0.18, 0.83])
    else:
        model = PointFlowModel(zdim=128, dims=(512, 512, 512), use_latent_flow=True)
        std, centre = 0.09, np.zeros(3)
    norm = {"R_model_target": np.eye(3).tolist(), "mean": list(-std * centre), "std": std}
    path = tmp / f"bench_{kind}.pt"
    save_prior_weights(path, model, norm)
    return ShapePrior.load(path, dtype=dtype, **kw)


def latent_for(prior: ShapePrior, kind: str) -> np.ndarray:
    """A latent: the fixture's for "small", an encoded aircraft-like cloud otherwise."""
    if kind == "small":
        return np.load(ROOT / "tests/data/pointflow/pf_small_fixture.npz")["enc_mean"][0]
    pts = aircraft_points(2048)
    return prior.encode(TARGET.to_world(pts), TARGET)


def aircraft_points(n: int) -> np.ndarray:
    """Surface samples (n, 3) of a FlightGear aircraft in the target frame, else a blob."""
    try:
        import json

        import trimesh

        from hfrecon.meshes import load_target

        split = json.loads((ROOT / "pipelines/flightgear_aircraft.json").read_text())
        root = next((p for p in FG_ROOTS if p.is_dir()), FG_ROOTS[0])
        mesh = load_target(root / split["val"][0], float(TARGET.size[0]))
        tm = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False)
        return np.asarray(trimesh.sample.sample_surface(tm, n, seed=0)[0])
    except Exception:  # no meshes on this machine: an aircraft-sized blob still gives a latent
        return np.random.default_rng(0).normal(0, 1.0, (n, 3)) * [3.0, 2.0, 0.6]


CPU: dict[str, float] = {}  # process CPU seconds of the last timed call (load-insensitive)


def timed(fn):
    """(fn(), wall seconds); the CPU seconds go to CPU['last']."""
    t, c = time.perf_counter(), time.process_time()
    out = fn()
    CPU["last"] = time.process_time() - c
    return out, time.perf_counter() - t


def seen_surface(prior, z) -> np.ndarray:
    """World points standing in for the measured + mirrored surface: the shape's own samples on
    the -y half of the target frame and their mirror image (what a side pass and the mirror see)."""
    _, xs = prior.calibration(z)
    pts = TARGET.to_target(prior.to_world(xs, TARGET))
    half = pts[pts[:, 1] < 0]
    return TARGET.to_world(np.concatenate([half, half * [1.0, -1.0, 1.0]]))


def bench_grid(prior, z, n: int, dense: bool, band_step: int = 0) -> dict:
    """Time P_g over an n^3 grid of the box (calibration timed separately, it is per latent);
    with `band_step`, also grid_mode 'band' on a coarse lattice of band_step cells."""
    prior._cal_cache.clear()
    _, t_cal = timed(lambda: prior.calibration(z))
    spec = box_grid(TARGET, n)
    g_sparse, t_sparse = timed(lambda: prior.occupancy_grid(z, spec, TARGET))
    out: dict[str, Any] = dict(
        n=n, t_cal=t_cal, t_sparse=t_sparse, stats=dict(prior.last_grid_stats), g=g_sparse
    )
    out["c_sparse"] = CPU["last"]
    if band_step:
        focus = seen_surface(prior, z)
        g_band, t_band = timed(
            lambda: prior.occupancy_band(
                z, spec, TARGET, focus, coarse_resolution=band_step * spec.resolution,
                band=PROCESS.band_width,
            )
        )  # fmt: skip
        out.update(g_band=g_band, t_band=t_band, c_band=CPU["last"], band_step=band_step)
        out["band_stats"] = dict(prior.last_grid_stats)
        out["band_mask"] = pg_grid.focus_band(
            focus, spec.origin, spec.resolution, spec.shape, PROCESS.band_width
        )
    if dense:
        g_dense, t_dense = timed(lambda: prior.occupancy_grid(z, spec, TARGET, dense=True))
        out.update(t_dense=t_dense, max_diff=float(np.abs(g_sparse - g_dense).max()))
        out["c_dense"] = CPU["last"]
        if band_step:
            err = np.abs(out["g_band"] - g_dense)
            out["band_err"] = float(err.max())
            out["band_err_focus"] = float(err[out["band_mask"]].max())
    return out


def report_grid(label: str, r: dict) -> None:
    s = r["stats"]
    line = (
        f"{label}: {r['n']}^3 sparse {r['t_sparse']:.1f} s wall / {r['c_sparse']:.1f} s CPU "
        f"(+ calibration {r['t_cal']:.1f} s), "
        f"evaluated {s['evaluated']}/{s['cells']} cells ({100 * s['evaluated'] / s['cells']:.1f}%)"
        f" in {s['rounds']} rounds, P_g>0.5 cells {int((r['g'] > 0.5).sum())}"
    )
    if "t_dense" in r:
        line += (
            f"; dense {r['t_dense']:.1f} s wall / {r['c_dense']:.1f} s CPU -> speed-up "
            f"x{r['t_dense'] / r['t_sparse']:.2f} wall, x{r['c_dense'] / r['c_sparse']:.2f} CPU, "
            f"max |P_sparse - P_dense| = {r['max_diff']:.2e}"
        )
    print(line, flush=True)
    if "t_band" in r:
        b = r["band_stats"]
        share = 100 * b["evaluated"] / b["cells"]
        line = (
            f"  band (coarse x{r['band_step']}): {r['t_band']:.1f} s wall / {r['c_band']:.1f} s "
            f"CPU, evaluated {b['evaluated']}/{b['cells']} cells ({share:.1f}%"
            f", focus {b['focus']}, rough coarse cells {b['rough']}/{b['probed']} probed)"
        )
        if "t_dense" in r:
            line += (
                f"; speed-up vs dense x{r['c_dense'] / r['c_band']:.2f} CPU, vs sparse "
                f"x{r['c_sparse'] / r['c_band']:.2f}; max |P_band - P_dense| = {r['band_err']:.2e}"
                f" (in the focus band {r['band_err_focus']:.2e})"
            )
        print(line, flush=True)


def tolerance_sweep(prior, z, tols, n_pts: int = 2048) -> None:
    """P_g error vs tolerance, against atol = rtol = 1e-6 float64, at points near the shape."""
    _, xs = prior.calibration(z)
    rng = np.random.default_rng(1)
    pts = prior.to_world(xs[:n_pts] + rng.normal(0, 0.3, (min(n_pts, len(xs)), 3)), TARGET)
    ref_prior = prior
    old = ref_prior.occupancy_tol
    ref_prior.occupancy_tol = 1e-6
    ref, t_ref = timed(lambda: ref_prior.occupancy(z, pts, TARGET))
    print(f"  tol 1e-06 (reference): {t_ref:.2f} s for {len(pts)} points", flush=True)
    for tol in tols:
        prior.occupancy_tol = tol
        p, t = timed(lambda: prior.occupancy(z, pts, TARGET))
        print(
            f"  tol {tol:.0e}: {t:.2f} s (x{t_ref / t:.2f} vs 1e-6), "
            f"max |dP_g| = {np.abs(p - ref).max():.2e}",
            flush=True,
        )
    prior.occupancy_tol = old


def dtype_compare(kind, tmp, z_of, weights, n_pts=4096) -> None:
    """float32 vs float64 on the same points: time and P_g difference."""
    res = {}
    for dt in ("float64", "float32"):
        pr = make_prior(kind, tmp, dt, weights)
        z = z_of(pr)
        pr.calibration(z)
        _, xs = pr.calibration(z)
        pts = pr.to_world(np.resize(xs, (n_pts, 3)) * 1.2, TARGET)
        res[dt] = timed(lambda pr=pr, z=z, pts=pts: pr.occupancy(z, pts, TARGET))
    d = np.abs(res["float32"][0] - res["float64"][0]).max()
    print(
        f"  float64 {res['float64'][1]:.2f} s, float32 {res['float32'][1]:.2f} s "
        f"(x{res['float64'][1] / res['float32'][1]:.2f}) for {n_pts} points; "
        f"max |P32 - P64| = {d:.2e}",
        flush=True,
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--n", type=int, default=64, help="grid cells per side")
    ap.add_argument("--quick", action="store_true", help="32^3 and fewer checks")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--weights", default=None, help="also bench a trained weights file")
    ap.add_argument("--only", choices=["small", "airplane", "weights"], default=None)
    ap.add_argument("--band-step", type=int, default=3, help="coarse cells of grid_mode 'band'")
    ap.add_argument("--dense-n", type=int, default=None, help="grid of the dense comparison")
    ap.add_argument("--grid-only", action="store_true", help="skip tolerance/dtype/threads")
    args = ap.parse_args()
    n = 32 if args.quick else args.n
    tmp = Path("/tmp") if Path("/tmp").is_dir() else Path(".")
    print(f"torch {torch.__version__}, threads {args.threads}", flush=True)

    kinds = [("small", None), ("airplane", None)]
    if args.weights:
        kinds.append(("weights", args.weights))
    for kind, weights in kinds:
        if args.only and kind != args.only:
            continue
        torch.set_num_threads(args.threads)
        prior = make_prior(kind, tmp, "float32", weights)
        z = latent_for(prior, "small" if kind == "small" else "airplane")
        print(f"\n== {kind} model: {prior.model.config()['dims']}, zdim {prior.model.zdim}")
        step = args.band_step
        report_grid(f"{kind} float32", bench_grid(prior, z, n, (kind == "small"), step))
        if kind != "small":  # dense at 64^3 is too slow here: compare on a coarser grid
            m = args.dense_n or (20 if args.quick else 24)
            report_grid(f"{kind} float32", bench_grid(prior, z, m, True, step))
        if args.grid_only:
            continue
        print("P_g error vs solver tolerance (float32):")
        tolerance_sweep(prior, z, (1e-2, 3e-3, 1e-3, 3e-4, 1e-4), 512 if args.quick else 2048)
        print("dtype:")
        dtype_compare(
            kind, tmp, lambda p, k=kind: latent_for(p, k), weights, 1024 if args.quick else 4096
        )
        if not args.quick:
            for th in (1, 2):
                torch.set_num_threads(th)
                _, xs = prior.calibration(z)
                pts = prior.to_world(np.resize(xs, (4096, 3)), TARGET)
                _, t = timed(lambda p=prior, z=z, pts=pts: p.occupancy(z, pts, TARGET))
                print(f"  threads {th}: {t:.2f} s for 4096 points", flush=True)


if __name__ == "__main__":
    main()
