"""The prior's gate at fewer encoder draws, offline on finished default runs: per dive the score
of each draw, the decision and weight the gate gives with the first 1, 2, ... `draws` of them,
and the gate's CPU seconds a draw.

    python3 scripts/bench_gate_draws.py RUNS_DIR [--draws 3] [--stop-margin 0.2] [--only a,b]
        [--json OUT]

Per dive the target cloud and the final run's random stream are rebuilt exactly as
`scripts/eval_gate.py` rebuilds them (the log's frames cropped into the run's voxel cloud, the
seed index counting skipped runs, the pipeline's encoder draw first); then `PriorGate.mean_score`'s
loop is unrolled: draw k's latent and score come from the same stream, so the gate with
`prior.gate_draws = k` scores the mean of the first k of them (its decision is `decide` of that
mean). A dive whose weight stays 0 or 1 at k draws keeps the fused grid of the run bit for bit
(the weight is the gate's only output the fusion reads); a down-weighted dive's fused grid moves
with its weight. The last three columns: this tree's gate (`prior.gate_stop_margin` =
--stop-margin) on the same stream, its draws, its weight (= when the run's) and its CPU s.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch
from eval_gate import final_gate_stream

from hfrecon.atomic import write_text


def final_stream(run, cfg, prior):
    """(target cloud, target frame, random stream) that the run's last gate received
    (`eval_gate.final_gate_stream`)."""
    pipe, rng = final_gate_stream(run, cfg, prior)
    return pipe.target_cloud.points(), pipe.target, rng


def draw_scores(gate, prior, points, target, rng, draws: int):
    """(score, CPU s) of each of `draws` encoder draws, in the order `mean_score` makes them."""
    p = gate.target_points(np.asarray(points, np.float64))
    out = []
    for _ in range(draws if len(p) > gate.encoder_points else 1):
        t0 = time.process_time()
        latent = gate.encode(prior, p, target, rng)
        out.append((gate.score(prior, latent, p, target, rng), time.process_time() - t0))
    return out, min(len(p), gate.points)


def main(argv=None) -> int:
    from hfrecon.evaluation import runs
    from hfrecon.prior import ShapePrior
    from hfrecon.prior.gate import PriorGate

    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("runs_dir", type=Path)
    ap.add_argument("--draws", type=int, default=3)
    ap.add_argument("--only", default="", help="comma-separated dive names")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument(
        "--stop-margin", type=float, default=0.2, help="prior.gate_stop_margin (0: off)"
    )
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    dirs = sorted(p for p in args.runs_dir.iterdir() if p.is_dir())
    if args.only:
        dirs = [p for p in dirs if p.name in args.only.split(",")]
    prior, rows = None, []
    ks = range(1, args.draws + 1)
    head = ["dive", "run's weight", *(f"draw {k}" for k in ks), *(f"w @{k}" for k in ks)]
    head += ["CPU s a draw", "draws @margin", "weight @margin", "gate CPU s @margin"]
    print("| " + " | ".join(head) + " |")
    print("|---" * (2 + 2 * args.draws + 4) + "|")
    for d in dirs:
        run = runs.load_run(d)
        cfg = runs.run_config(run)
        if prior is None:
            prior = ShapePrior.from_config(cfg.prior)
        gate = PriorGate.from_config(cfg.prior, prior.card, cfg.detect)
        cloud, target, rng = final_stream(run, cfg, prior)
        scores, n = draw_scores(gate, prior, cloud, target, rng, args.draws)
        decisions = [gate.decide(float(np.mean([s for s, _ in scores[:k]])), n) for k in ks]
        stored = run.summary["prior_gate"]["final"]
        k = int(stored.get("draws") or args.draws)  # a run with the gate's stop drew fewer
        if k <= args.draws:
            assert abs(decisions[k - 1].score - stored["score"]) < 1e-9, (d.name, k, stored)
        # this tree's gate with the run's own config, on the same stream rebuilt
        cloud, target, rng = final_stream(run, cfg, prior)
        now = PriorGate.from_config(cfg.prior, prior.card, cfg.detect)
        now.stop_margin = args.stop_margin
        t0 = time.process_time()
        mine = now(prior, cloud, target, rng)
        gate_cpu = time.process_time() - t0
        cells = " | ".join(f"{s:.3f}" for s, _ in scores)
        ws = " | ".join(f"{x.weight:.3f}" for x in decisions)
        cpu = np.mean([c for _, c in scores])
        same = "=" if mine.weight == stored["weight"] else "CHANGED"
        print(
            f"| {d.name} | {stored['weight']:.3f} | {cells} | {ws} | {cpu:.2f} | "
            f"{mine.draws} | {mine.weight:.3f} {same} | {gate_cpu:.2f} |",
            flush=True,
        )
        rows.append(
            dict(dive=d.name, stored=stored, scores=[s for s, _ in scores],
                 decisions=[x.as_dict() for x in decisions], cpu_s_draw=cpu,
                 margin=dict(draws=mine.draws, weight=mine.weight, cpu_s=gate_cpu))
        )  # fmt: skip
    if args.json is not None:
        write_text(args.json, json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
