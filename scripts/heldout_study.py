"""Issue 17 (heldout-19): where the fused map's cell F falls below hits + mirror when the gate
leaves the prior out, and what a re-fusion of the run's own stored grids scores.

    python3 scripts/heldout_study.py capture RUNS_DIR --out CAP_DIR [--only a,b]
    python3 scripts/heldout_study.py diagnose RUNS_DIR CAP_DIR [--only a,b]
    python3 scripts/heldout_study.py refuse RUNS_DIR CAP_DIR [--set k=v ...] [--surface]

`capture` replays each run's log once (no prior, no Hilbert update): the cells the rays observed,
the hits + mirror baseline grid (`evaluate`'s), and the pass tally's free grid as the run's
fusion read it (`PassTally.free` at the run's `fusion.free_pass_*`). `diagnose` splits each
method's predicted cells at its best cell-F threshold into near the truth / occluded / observed
without hits / observed with hits, and prints cell F per threshold for fused and hits + mirror.
`refuse` fuses the stored Hilbert, mirror and counts grids with the run's rule at the gate's
weight (checked against the stored fused grid where the config is unchanged) under `--set`
overrides of the fusion config and scores cell F (and surface F with `--surface`)."""

from __future__ import annotations

import argparse
import itertools
import json
from pathlib import Path

import numpy as np

from hfrecon import fusion
from hfrecon.evaluation import cells as cellm

POE_HM = "hilbert_mirror"  # Hilbert + mirror (poe), the outside assessors' column


def _runs(runs_dir: Path, only: str) -> list[Path]:
    dirs = sorted(p for p in runs_dir.iterdir() if p.is_dir() and any(p.glob("*.fused.npz")))
    return [p for p in dirs if not only or p.name in only.split(",")]


def capture(run_dir: Path, out: Path) -> None:
    """Observed cells, hits + mirror and the free grid of one run (see the module docstring)."""
    from hfrecon.evaluation import baselines, runs
    from hfrecon.evaluation.observed import observed_mask
    from hfrecon.pipeline import ReconPipeline

    run = runs.load_run(run_dir)
    cfg = runs.run_config(run)
    cfg.fusion.experts = [e for e in cfg.fusion.experts if e != "prior"]
    pipe = ReconPipeline.from_config(cfg)
    assert run.log_path is not None and run.T_world_target is not None
    counter = baselines.HitCounter(
        run.spec, baselines.symmetry_transform(run.T_world_target, cfg.target)
    )
    lo, hi = cfg.workspace.min_range, cfg.workspace.max_range

    def tally(frames):
        for frame in frames:
            pts, w = pipe._crop(frame)
            if pipe.hit_counts is not None:
                pipe.hit_counts.add(pts, weights=w, origin=frame.origin_world)
            yield frame

    frames = itertools.islice(runs.log_frames(run.log_path, cfg), cfg.max_frames)
    observed = observed_mask(counter.watch(baselines.cropped(tally(frames), lo, hi)), run.spec)
    hc = pipe.hit_counts
    free = hc.free(run.spec) if hc is not None else None
    np.savez_compressed(
        out / f"{run_dir.name}.npz", observed=observed, hits_mirror=counter.grids()["hits_mirror"],
        free=np.ones(run.spec.shape, np.float32) if free is None else free,
        has_free=free is not None,
    )  # fmt: skip


def _load(run_dir: Path, cap: Path):
    from hfrecon.evaluation import runs
    from hfrecon.truth import Truth

    run = runs.load_run(run_dir)
    f = cap / f"{run_dir.name}.npz"
    c = dict(np.load(f)) if f.is_file() else {}  # not captured: no free grid, no rays
    truth = Truth.load(runs.default_truth_path(run))
    return run, runs.run_config(run), c, truth


def poe_hm(grids: dict[str, np.ndarray], mask: np.ndarray) -> np.ndarray:
    """Hilbert + mirror by `fusion.poe` inside the mask (the Hilbert map outside)."""
    out = np.array(grids["hilbert"], np.float32)
    out[mask] = fusion.poe({"h": grids["hilbert"][mask], "m": grids["mirror"][mask]})
    return out


def with_overrides(cfg, items: list[str]):
    """The config with `--set section.key=value` items applied (as `hfrecon batch --set`)."""
    from hfrecon.config import PipelineConfig
    from hfrecon.config.files import _deep_merge, _parse_override

    data = cfg.model_dump()
    for item in items:
        data = _deep_merge(data, _parse_override(item))
    return PipelineConfig.model_validate(data)


def unsupported_weight_one(
    cfg, grids, weight: float, reach: int, free: np.ndarray | None = None
) -> dict[str, np.ndarray]:
    """A prototype: the mirror grid pre-divided in log-odds by the unseen weight where the
    Hilbert map is unknown, P_m > 0.5 and no (mirrored) hit lies within `reach` cells, so the
    rule's weight leaves P_m as it is there (weight 1 away from the mirrored hits)."""
    from scipy.ndimage import binary_dilation

    f = cfg.fusion
    w_out = f.mirror_weight_unseen_unexplained
    w_out = f.mirror_weight_unseen if w_out is None else w_out
    w = w_out + weight * (f.mirror_weight_unseen - w_out)
    h, m = grids["hilbert"], np.array(grids["mirror"], np.float32)
    hit = grids["counts"] > 0
    if reach > 0:
        hit = np.asarray(binary_dilation(hit, np.ones((3, 3, 3), bool), iterations=reach), bool)
    sel = (np.abs(h.astype(np.float64) - 0.5) <= 1e-6) & (m > 0.5) & ~hit
    if free is not None:  # only where rays crossed the cell's mirror image without a return
        sel &= free < 1.0
    p = np.clip(m[sel].astype(np.float64), 1e-12, 1 - 1e-12)
    m[sel] = 1.0 / (1.0 + np.exp(-np.log(p / (1 - p)) / w))
    return dict(grids, mirror=m)


def refused(
    cfg, run, free, weight: float, mesher, reach: int = -1, crossed: bool = False
) -> np.ndarray:
    """The run's fusion of its stored experts at `weight`, as `process` writes it."""
    from eval_gate import refuse  # scripts/eval_gate.py: the one re-fusion of a run's grids

    grids = run.grids
    if reach >= 0:
        grids = unsupported_weight_one(cfg, grids, weight, reach, free if crossed else None)
    return refuse(cfg, mesher, grids, run.target_mask, weight, free)


def split(grid: np.ndarray, t: float, ci: cellm.CellIndex, observed, hits) -> dict[str, int]:
    """The predicted cells (P > t) of the scored cells: near the truth, and the far ones by
    where they lie (occluded; observed, no (mirrored) hit; observed with a hit)."""
    p = grid.ravel()[ci.cells] > t
    far = p & ~ci.near_target
    occ = ~np.asarray(observed, bool).ravel()[ci.cells]
    hit = hits.ravel()[ci.cells] > 0
    return dict(pred=int(p.sum()), near=int((p & ci.near_target).sum()),
                far_occluded=int((far & occ).sum()), far_seen_nohit=int((far & ~occ & ~hit).sum()),
                far_seen_hit=int((far & ~occ & hit).sum()))  # fmt: skip


def f_at(grid: np.ndarray, ci: cellm.CellIndex, t: float) -> float:
    """The cell F-score of `grid` at the one threshold `t` (`cells.cell_scores`'s terms)."""
    p = np.asarray(grid, np.float64).ravel()[ci.cells]
    best = np.full(ci.n_samples, -np.inf)
    np.maximum.at(best, ci.owner, p[ci.pos])
    pred = p > t
    precision = float(ci.near_target[pred].mean()) if pred.any() else 0.0
    recall = float((best > t).mean()) if ci.n_samples else 0.0
    return 2 * precision * recall / (precision + recall) if precision + recall > 0 else 0.0


def diagnose(args) -> None:
    from hfrecon.evaluation.metrics import TruthIndex

    for d in _runs(args.runs_dir, args.only):
        run, cfg, c, truth = _load(d, args.cap)
        ci = cellm.CellIndex.build(TruthIndex.build(truth), run.spec, run.target_mask)
        g = dict(run.grids, hits_mirror=c["hits_mirror"])
        g[POE_HM] = poe_hm(run.grids, run.target_mask)
        print(f"## {d.name} (cell tau {ci.tau:.3f} m, {len(ci.cells)} scored cells)")
        for name in ("fused", "hits_mirror", "counts", POE_HM, "hilbert", "mirror"):
            s = cellm.cell_scores(g[name], ci)
            sp = split(g[name], s["threshold"], ci, c["observed"], run.grids["counts"])
            print(f"  {name:14s} cellF {s['fscore']:.4f} P {s['precision']:.3f} "
                  f"R {s['recall']:.3f} t {s['threshold']:.2f} {sp}")  # fmt: skip
        if args.curve:
            for name in ("fused", "hits_mirror"):
                row = [f"{t:.2f}:{f_at(g[name], ci, t):.3f}" for t in cellm.THRESHOLDS[::2]]
                print(f"  {name} by threshold: " + " ".join(row))


def refuse(args) -> None:
    from hfrecon.evaluation.metrics import TruthIndex
    from hfrecon.evaluation.observed import observed_from_hilbert
    from hfrecon.evaluation.scoring import evaluate_grids
    from hfrecon.meshing import Mesher

    rows = []
    for d in _runs(args.runs_dir, args.only):
        run, cfg, c, truth = _load(d, args.cap)
        w = float(run.summary["prior_gate"]["final"]["weight"])
        free = c["free"] if bool(c.get("has_free", False)) else None
        mesher = Mesher.from_config(cfg.meshing)
        base = None if args.no_check else refused(cfg, run, free, w, mesher)
        same = -1 if base is None else int(np.count_nonzero(base != run.grids["fused"]))
        if args.set:  # the overrides' mesher too (a preset without the ridge)
            cfg = with_overrides(cfg, args.set)
            mesher = Mesher.from_config(cfg.meshing)
        new = (
            refused(cfg, run, free, w, mesher, args.reach, args.crossed)
            if args.set or args.reach >= 0 or base is None
            else base
        )
        ci = cellm.CellIndex.build(TruthIndex.build(truth), run.spec, run.target_mask)
        row = dict(dive=d.name, weight=w, base_cells_differ=same,
                   cell_base=cellm.cell_scores(run.grids["fused"], ci)["fscore"],
                   cell_new=cellm.cell_scores(new, ci)["fscore"],
                   cell_hm=cellm.cell_scores(c["hits_mirror"], ci)["fscore"] if c else np.nan,
                   changed_cells=int(np.count_nonzero(new != run.grids["fused"])))  # fmt: skip
        if args.surface:
            seen = c.get("observed")  # not captured: the Hilbert map's (evaluate's fallback)
            seen = observed_from_hilbert(run.grids["hilbert"]) if seen is None else seen
            run.grids = {"fused": new}
            ev = evaluate_grids(run, truth, observed=seen, level=cfg.meshing.level,
                                mesher=mesher)  # fmt: skip
            row["f_new"] = ev.report["methods"]["fused"]["surface"]["fscore"]
        rows.append(row)
        print(json.dumps(row), flush=True)
    n = len(rows)
    for k in ("cell_base", "cell_new", "cell_hm", "f_new"):
        if rows and k in rows[0]:
            print(f"mean {k} {sum(r[k] for r in rows) / n:.4f}")
    print("worst cell_new - cell_hm", min((r["cell_new"] - r["cell_hm"], r["dive"]) for r in rows))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    a = sub.add_parser("capture")
    a.add_argument("runs_dir", type=Path)
    a.add_argument("--out", type=Path, required=True)
    a.add_argument("--only", default="")
    for name in ("diagnose", "refuse"):
        b = sub.add_parser(name)
        b.add_argument("runs_dir", type=Path)
        b.add_argument("cap", type=Path)
        b.add_argument("--only", default="")
        b.add_argument("--set", action="append", default=[])
        b.add_argument("--surface", action="store_true")
        b.add_argument("--curve", action="store_true")
        b.add_argument("--reach", type=int, default=-1, help="prototype: unsupported_weight_one")
        b.add_argument("--crossed", action="store_true", help="prototype: and free < 1 only")
        b.add_argument("--no-check", action="store_true", help="no re-fusion check")
    args = ap.parse_args(argv)
    if args.cmd == "capture":
        args.out.mkdir(parents=True, exist_ok=True)
        for d in _runs(args.runs_dir, args.only):
            capture(d, args.out)
            print(f"captured {d.name}", flush=True)
    elif args.cmd == "diagnose":
        diagnose(args)
    else:
        refuse(args)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
