"""The prior's applicability gate on finished default runs: its decision per dive and the fused
F-score with the gate against the run without it and with the prior left out (weight 0).

    python3 scripts/eval_gate.py RUNS_DIR [--weights FILE] [--only a,b] [--json OUT]

RUNS_DIR holds one default-config run folder per dive (`hfrecon batch pipelines/suite-dev.toml`
or `hfrecon process`; each `.fused.npz` carries every expert grid). Per dive:
1. the gate's decision on the run's LAST prior run, made exactly as `ReconPipeline` makes it:
   the target cloud rebuilt from the log (same crop, same voxel cloud), the same encoder draw
   (seed [cfg.seed, prior_runs + prior_skipped - 1]), `PriorGate` from the config and the
   weights' card;
2. the fused grid re-made from the run's own expert grids with the run's OWN fusion (its
   config's `fusion.rule_from_config` over `fusion.experts`, the pass tally's free grid
   replayed from the log as the pipeline builds it, the prior at the gate's weight, then
   `Mesher.surface_grid` and the tie order), compared with the stored fused grid at the run's
   weight (`refused_cells_differ`: the blind cells' lift, `fusion_blind`, needs the flow and
   is not re-made, so a run with the prior in may differ there), and at weight 0
   (Hilbert + mirror + counts: no prior, no lift: exact);
3. each scored with `hfrecon.evaluation.evaluate_grids` (the run's mesher and level, the
   observed cells from the log's rays), the surface F-score at the default 3 cells; the run's
   own eval.json gives the default's, the prior left out is scored where the gate's weight is
   below 1 (every dive with --hm-all).
Re-fusing the stored grids is what a rerun with the gate would compute: the Hilbert, mirror,
counts and prior grids and the free grid do not depend on the prior's weight.
"""

from __future__ import annotations

import argparse
import itertools
import json
import time
from pathlib import Path

import numpy as np
import torch

from hfrecon import fusion
from hfrecon.atomic import write_text


def final_gate_stream(run, cfg, prior, *, tally: bool = False):
    """(pipeline, random stream) as the run's last gate received them: the log's frames cropped
    into the pipeline's voxel cloud (`pipe.target_cloud`), the seed index counting the runs
    skipped on unread frames, and the stream after the pipeline's own encoder draw. With
    `tally`, the frames go to the pipeline's hit counts and pass tally too (`pipe.hit_counts`,
    when the config fuses counts: the fusion's free grid)."""
    from hfrecon.io.mcap_source import FrameSource
    from hfrecon.pipeline import ReconPipeline

    pipe = ReconPipeline.from_config(cfg, prior=prior)
    assert run.log_path is not None, f"{run.run_dir}: the summary names no log"
    frames = FrameSource.from_config(run.log_path, cfg.input)
    for frame in itertools.islice(frames, cfg.max_frames):  # a --max-frames run: its frames
        pts, w = pipe._crop(frame)
        pipe.workspace.observe(pts)
        if tally and pipe.hit_counts is not None:
            pipe.hit_counts.add(pts, weights=w, origin=frame.origin_world)
        pipe.target_cloud.add(pts[pipe.target.inside(pts, pipe.workspace.margin)])
    counts = run.summary["counts"]  # runs skipped on unread frames keep their seed index
    runs = int(counts["prior_runs"]) + int(counts.get("prior_skipped", 0))
    rng = np.random.default_rng([pipe.seed, runs - 1])
    n = len(pipe.target_cloud.points())
    if n > cfg.prior.encoder_points:  # the pipeline's encoder draw, then the gate's
        rng.choice(n, cfg.prior.encoder_points, replace=False)
    return pipe, rng


def gate_decision(run, cfg, prior):
    """(the gate's decision on the run's last prior run (see the module docstring), the pass
    tally's free grid over the run's grid, or None without one)."""
    from hfrecon.prior.gate import PriorGate

    pipe, rng = final_gate_stream(run, cfg, prior, tally=True)
    gate = PriorGate.from_config(cfg.prior, prior.card, cfg.detect)
    d = gate(prior, pipe.target_cloud.points(), pipe.target, rng).as_dict()
    d["target_points"] = len(pipe.target_cloud)
    d["summary_target_points"] = int(run.summary["counts"]["target_points"])
    free = pipe.hit_counts.free(run.spec) if pipe.hit_counts is not None else None
    return d, free


def refuse(cfg, mesher, grids, mask, weight, free):
    """The run's own fusion (its config's rule and experts, the free grid) at a prior weight,
    as `process` writes it: the surface grid (`Mesher.surface_grid`) in its tie order."""
    rule = fusion.rule_from_config(cfg.fusion)
    experts = [e for e in cfg.fusion.experts if e in grids]
    fused = fusion.fuse(grids, mask, rule, experts, prior_weight=weight, free=free)
    surface = mesher.surface_grid(fused, mask)
    return np.asarray(fusion.order_ties(rule, surface, grids, mask), np.float32)


def main(argv=None) -> int:
    from hfrecon.evaluation import baselines, runs
    from hfrecon.evaluation.observed import observed_mask
    from hfrecon.evaluation.scoring import evaluate_grids
    from hfrecon.meshing import Mesher
    from hfrecon.prior import ShapePrior
    from hfrecon.truth import Truth

    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("runs_dir", type=Path)
    ap.add_argument("--weights", default=None, help="prior weights (default: the config's)")
    ap.add_argument("--only", default="", help="comma-separated dive names")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--hm-all", action="store_true", help="score the prior out on every dive")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    dirs = sorted(p for p in args.runs_dir.iterdir() if p.is_dir())
    if args.only:
        dirs = [p for p in dirs if p.name in args.only.split(",")]
    prior, rows = None, []
    print("| dive | gate score | range | decision | weight | F default | F gated | F prior out | "
          "cells differ |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|---|")
    for d in dirs:
        t0 = time.perf_counter()
        run = runs.load_run(d)
        cfg = runs.run_config(run)
        if args.weights:
            cfg.prior.weights = args.weights
        if prior is None:
            prior = ShapePrior.from_config(cfg.prior)
        dec, free = gate_decision(run, cfg, prior)
        grids, mask = run.grids, run.target_mask
        mesher = Mesher.from_config(cfg.meshing)
        stored_w = float(run.summary["prior_gate"]["final"]["weight"])
        differ = int(np.count_nonzero(refuse(cfg, mesher, grids, mask, stored_w, free)
                                      != grids["fused"]))  # fmt: skip
        f: dict[str, float | None] = {"default": None, "gated": None, "hm": None}
        stored = run.paths.folder / f"{run.stem}.eval.json"
        if stored.is_file():  # the run's own evaluation of its fused grid
            f["default"] = json.loads(stored.read_text())["methods"]["fused"]["surface"]["fscore"]
        w = dec["weight"]
        todo = [("default", stored_w)] if f["default"] is None else []
        todo += [("hm", 0.0)] if (w < 1.0 or args.hm_all) else []
        todo += [("gated", w)] if 0.0 < w < 1.0 else []
        if todo:
            assert run.log_path is not None
            lo, hi = cfg.workspace.min_range, cfg.workspace.max_range
            frames = baselines.cropped(runs.log_frames(run.log_path, cfg), lo, hi)
            observed = observed_mask(frames, run.spec)
            truth = Truth.load(runs.default_truth_path(run))
        for name, weight in todo:
            run.grids = {"fused": refuse(cfg, mesher, grids, mask, weight, free)}
            ev = evaluate_grids(
                run, truth, observed=observed, level=cfg.meshing.level, mesher=mesher
            )
            f[name] = ev.report["methods"]["fused"]["surface"]["fscore"]
        if f["gated"] is None:
            f["gated"] = f["default"] if w >= 1.0 else f["hm"]
        rng_ = dec["range"] or [float("nan")] * 2
        score = dec["score"] if dec["score"] is not None else float("nan")
        print(
            f"| {d.name} | {score:.2f} | {rng_[0]:.2f} .. {rng_[1]:.2f} | {dec['decision']} | "
            f"{dec['weight']:.2f} | {_f(f['default'])} | {_f(f['gated'])} | {_f(f['hm'])} | "
            f"{differ} |",
            flush=True,
        )
        rows.append(
            dict(dive=d.name, gate=dec, fscore=f, refused_cells_differ=differ,
                 seconds=round(time.perf_counter() - t0, 1))
        )  # fmt: skip
    if args.json is not None:
        write_text(args.json, json.dumps(rows, indent=1))
    return 0


def _f(v) -> str:
    return "-" if v is None else f"{v:.3f}"


if __name__ == "__main__":
    raise SystemExit(main())
