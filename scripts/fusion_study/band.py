"""Issue 16 / 18, seventh pass: P_g at cell resolution (`ShapePrior.occupancy_band`) re-fused
with a run's saved grids, against the run's own (coarse, 1 m) P_g.

    python3 -m scripts.fusion_study.band pg RUNS RESULTS [--dives a,b] [--width 0.1]
    python3 -m scripts.fusion_study.band score RUNS RESULTS SRC:NAME[,SRC:NAME...] [--dives a,b]

`pg` (cached in RESULTS/_pg/<dive>-<tag>.npz): the latent is the prior's encoding of the run's
hit cells (as `scripts/bench_pg_band.py`), the band the cells within `--width` of the measured,
mirrored and `--samples` completion points (the prior's own surface), evaluated without growth;
elsewhere the coarse sparse grid at `fusion.prior_resolution`, interpolated. The same latent's
coarse grid alone is saved too ("coarse"), so the two differ only in where the flow is exact.

`score`: SRC is the P_g the fusion reads (`saved`: the run's; `coarse`; `band`; `mix`: coarse
in the fusion, the band in the blind-cell rule; `smix`: the run's own P_g in the fusion, the band
in the blind-cell rule), NAME a `sixth` lever name (the default is
`x_tp0.25_k10_mw4_pos1`), plus `_ex1` (the blind-cell prior only where the band evaluated P_g
exactly) and `_th<p>` (there only where P_g >= p). Results go to RESULTS/<SRC>-<NAME>/<dive>.json
like `study score`, so `study table` reads them."""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from hfrecon.fusion_blind import blind_cells, lift, on_prior_ridge

from .dives import campaign_runs, load_dive, score
from .passes import attach_passes
from .sixth import DEFAULT, _finish, _tempered, parse
from .study import CAMPAIGN, _write
from .variants import fused_grid, prior_weight

SKIP_KINDS = ("ship", "box")  # the gate gives the prior weight 0 there: P_g is not read


def _tag(width: float, samples: int, only_samples: bool = False, seed: int = 0) -> str:
    return (
        f"w{width:g}-s{samples}" + ("-ps" if only_samples else "") + (f"-r{seed}" if seed else "")
    )


def compute_pg(
    npz: Path, out: Path, width: float, samples: int, only_samples: bool, seed: int = 0
) -> None:
    """Band and coarse P_g of one run, at the run's full grid (saved P_g outside the target
    box), and the mask of the cells the band evaluated exactly; CPU seconds of each."""
    import torch

    from hfrecon.prior.shape_prior import ShapePrior
    from hfrecon.workspace import coarse_spec, upsample

    from ..bench_pg_band import CFG, load_run, mirrored

    torch.manual_seed(0)
    prior = ShapePrior.from_config(CFG.prior)
    target, spec, seen = load_run(npz)
    rng = np.random.default_rng(seed)  # which hit cells the encoder sees (0: the bench's)
    z = prior.encode(seen[rng.choice(len(seen), min(len(seen), 4096), replace=False)], target)
    c0 = time.process_time()
    pts = prior.sample(z, samples, target, temperature=CFG.prior.temperature)
    t_samples = time.process_time() - c0
    focus = pts if only_samples else np.concatenate([seen, mirrored(target, seen), pts])
    c0 = time.process_time()
    band = prior.occupancy_band(
        z, spec, target, focus, coarse_resolution=CFG.fusion.prior_resolution, band=width,
        grow=False,
    )  # fmt: skip
    t_band = time.process_time() - c0
    stats = dict(prior.last_grid_stats)
    cspec = coarse_spec(spec, CFG.fusion.prior_resolution)
    c0 = time.process_time()
    coarse = upsample(prior.occupancy_grid(z, cspec, target), cspec, spec)
    t_coarse = time.process_time() - c0
    d = np.load(npz)
    mask = d["target_mask"]
    ix = np.argwhere(mask)
    lo, hi = ix.min(0), ix.max(0) + 1
    sub = tuple(slice(int(a), int(b)) for a, b in zip(lo, hi, strict=True))
    from hfrecon.prior import pg_grid

    exact = np.zeros(mask.shape, bool)
    exact[sub] = pg_grid.focus_band(focus, spec.origin, spec.resolution, spec.shape, width)
    full_b, full_c = np.array(d["prior"], np.float32), np.array(d["prior"], np.float32)
    full_b[sub], full_c[sub] = band, coarse
    saved = np.asarray(d["prior"], np.float64)[sub][mask[sub]]
    out.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(out, band=full_b, coarse=full_c, exact=exact)
    info = dict(
        cells=int(np.prod(spec.shape)), evaluated=int(stats.get("evaluated", 0)),
        band_cpu_s=t_band, coarse_cpu_s=t_coarse, samples_cpu_s=t_samples,
        coarse_vs_saved_max=float(np.abs(coarse[mask[sub]] - saved).max()),
        coarse_vs_saved_mean=float(np.abs(coarse[mask[sub]] - saved).mean()),
    )  # fmt: skip
    _write(out.with_suffix(".json"), info)
    print(f"  {npz.name}: {info}", file=sys.stderr, flush=True)


def blind_band(
    dive, fused, opts: dict, exact: np.ndarray | None, pg_blind: np.ndarray | None = None
) -> np.ndarray:
    """sixth's blind lever (P = max(P, sigmoid(logit floor + w g logit P_g)) where neither the
    Hilbert map nor the mirror reached), optionally only where P_g is exact / above `th`."""
    g = dive.grids
    if pg_blind is not None:  # "mix": the fusion reads one P_g, the blind-cell rule another
        g = g | {"prior": pg_blind}
    blind = blind_cells(g, dive.mask)
    if opts.get("ex") and exact is not None:
        blind &= exact
    if "th" in opts:
        blind &= g["prior"] >= opts["th"]
    if opts.get("pr", 0) > 0:  # only on the ridge of P_g itself (smoothed by pr cells)
        blind = on_prior_ridge(g["prior"], blind, opts["pr"], 0.6)
    pw = prior_weight(dive, DEFAULT)
    if pw <= 0:  # the gate left the prior out (ships, boxes): nothing to let speak
        return fused
    return lift(
        np.array(fused, np.float32), blind, g["prior"], opts["blind"] * pw, opts.get("bfloor", 0.5)
    )


def build(
    dive, name: str, exact: np.ndarray | None, pg_blind: np.ndarray | None = None
) -> np.ndarray:
    parts = name.split("_")
    extra = {p[:2]: float(p[2:]) for p in parts if p[:2] in ("ex", "th")}
    opts = parse("_".join(p for p in parts if p[:2] not in ("ex", "th"))) | extra
    v = replace(DEFAULT, mirror_weight=opts.get("mw", DEFAULT.mirror_weight))
    fused = fused_grid(dive, v) if "tp" not in opts else _tempered(dive, v, opts)
    if "blind" in opts:
        fused = blind_band(dive, fused, opts, exact, pg_blind)
    return _finish(dive, v, opts, fused)


def _crop(run_dir: Path, dive, full: np.ndarray) -> np.ndarray:
    from .dives import PAD

    mask = np.load(run_dir / f"{run_dir.name}.fused.npz")["target_mask"]
    where = np.argwhere(mask)
    lo = np.maximum(where.min(axis=0) - PAD, 0)
    sl = tuple(slice(int(a), int(a) + n) for a, n in zip(lo, dive.spec.shape, strict=True))
    return np.ascontiguousarray(full[sl])


def main(argv: list[str]) -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("cmd", choices=("pg", "score"))
    ap.add_argument("runs", type=Path)
    ap.add_argument("results", type=Path)
    ap.add_argument("names", nargs="?", default="")
    ap.add_argument("--dives", default="")
    ap.add_argument("--width", type=float, default=0.1)
    ap.add_argument("--samples", type=int, default=8192)
    ap.add_argument("--only-samples", action="store_true", help="band around the samples only")
    ap.add_argument("--seed", type=int, default=0, help="the encoder's subset of hit cells")
    a = ap.parse_args(argv)
    sims = campaign_runs(CAMPAIGN)
    tag = _tag(a.width, a.samples, a.only_samples, a.seed)
    stems = [d for d in a.dives.split(",") if d] or sorted(sims)
    for stem in stems:
        run_dir = a.runs / stem
        if not (run_dir / f"{stem}.eval.json").exists():
            continue
        kind = {"ship-hull": "ship", "box-structure": "box"}.get(sims[stem].get("mesh", ""), "")
        cache = a.results / "_pg" / f"{stem}-{tag}.npz"
        if a.cmd == "pg":
            if kind not in SKIP_KINDS and not cache.exists():
                compute_pg(
                    run_dir / f"{stem}.fused.npz", cache, a.width, a.samples, a.only_samples, a.seed
                )
            continue
        names = a.names.split(",")
        todo = [n for n in names if not (a.results / n.replace(":", "-") / f"{stem}.json").exists()]
        if not todo:
            continue
        dive = load_dive(run_dir, sims[stem])
        dive.passes = {0.3: attach_passes(dive, run_dir, a.results, 0.3)}
        pg = np.load(cache) if cache.exists() else None
        saved = dive.grids["prior"]
        for n in todo:
            src, name = n.split(":")
            exact, pg_blind = None, None
            dive.grids["prior"] = saved
            if pg is not None and src != "saved":
                exact = _crop(run_dir, dive, pg["exact"])
                if src in ("mix", "smix"):
                    pg_blind = _crop(run_dir, dive, pg["band"])
                if src != "smix":
                    dive.grids["prior"] = _crop(
                        run_dir, dive, pg["coarse" if src == "mix" else src]
                    )
            t0 = time.perf_counter()
            s = score(dive, build(dive, name, exact, pg_blind))
            s |= {"kind": dive.kind, "trajectory": dive.trajectory, "fit": dive.fit}
            _write(a.results / n.replace(":", "-") / f"{stem}.json", s)
            print(f"{stem} {n}: F {s['f']:.4f} cell {s['cell_f']:.4f} AUC {s['auc']:.4f} "
                  f"unseen {s['unseen_recall']:.4f} ({time.perf_counter() - t0:.1f} s)",
                  file=sys.stderr, flush=True)  # fmt: skip


if __name__ == "__main__":
    main(sys.argv[1:])
