"""Calibrate the prior's applicability gate on the prior's own TRAIN shapes; store it in the card.

    python3 scripts/calibrate_gate.py [--weights hfrecon/prior/weights/aircraft.pt]
        [--data-root /tmp/fg/data] [--split pipelines/flightgear_aircraft.json]
        [--views 4] [--surface-points 4000] [--noise 0.002,0.02] [--only N] [--dry-run]
        [--set KEY=VALUE ...] [--lengths 7,20]
        [--out WEIGHTS] [--json FILE]

Each train mesh (canonical target frame, length 1) gets `--surface-points` area-weighted surface
samples and `--views` partial views made as the sonar makes them (`hfrecon.prior.partial.
random_pass_views`: view 0 the side pass, the others random passes / viewpoints, exact ray
casting). The seen points get Gaussian jitter, its std drawn per view in `--noise` target
lengths (sonar noise and the pipeline's 5 cm voxel cloud on a 7-20 m target), and are encoded
and scored with the gate's own `PriorGate.encode` / `PriorGate.score` (its `prior.gate_solver`,
recorded in the card's `solvers` with the prior's; `prior.encoder_points`,
`prior.gate_points`, `prior.gate_trim`; no mirror image, as the gate encodes). The quantiles
of those scores go to
`card["gate"]`; the weights file is rewritten with the SAME model weights, normalisation and
calibration dict (only the card changes). With `--set prior.gate_shift=D` each view's score
is, as the pipeline's, the minimum over the box and the box moved +-D m along its y (`PriorGate.
shift_scores`; D / L target lengths, L drawn per view in `--lengths`, on a generator of its own,
so the views themselves are the unshifted calibration's). Everything is seeded: the same mesh
set, arguments and weights give the same card.
"""

from __future__ import annotations

import argparse
import copy
import hashlib
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

from hfrecon.atomic import write_text
from hfrecon.config import PipelineConfig, load_config
from hfrecon.geometry import TargetFrame
from hfrecon.meshes import load_target, sample_surface
from hfrecon.prior import ShapePrior
from hfrecon.prior.checkpoint import DEFAULT_WEIGHTS, load_prior_weights, save_prior_weights
from hfrecon.prior.dataset import flightgear_split
from hfrecon.prior.gate import GATE_FORMAT, QUANTILES, PriorGate
from hfrecon.prior.partial import random_pass_views


def state_sha(sd: dict) -> str:
    """sha256 over the state dict's tensors (names and bytes): the model weights' identity."""
    h = hashlib.sha256()
    for k in sorted(sd):
        h.update(k.encode())
        h.update(sd[k].detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()


def view_scores(prior, gate, cfg, path: Path, args, index: int) -> list[float]:
    """Gate scores of the partial views of one mesh."""
    mesh = load_target(path, 1.0)
    rng = np.random.default_rng([args.seed, index])
    pts = sample_surface(mesh, args.surface_points, rng)[0]
    masks = random_pass_views(mesh, pts, args.views, rng)
    ext = pts.max(0) - pts.min(0)
    target = TargetFrame.from_pose((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (1.0, ext[1], ext[2]))
    out = []
    for j, m in enumerate(masks):
        sigma = rng.uniform(*args.noise)
        seen = pts[m] + rng.normal(0.0, sigma, (int(m.sum()), 3))
        z = gate.encode(prior, seen, target, rng)
        s = gate.score(prior, z, seen, target, rng)
        if cfg.prior.gate_shift > 0:  # the pipeline's minimum over the box moved along its y
            own = np.random.default_rng([args.seed, index, j, 1])  # the other views' draws kept
            length = own.uniform(*args.lengths)  # the view's target length, m
            shifted = copy.copy(gate)
            shifted.shift = cfg.prior.gate_shift / length  # in the view's target lengths
            # (the view's box is 1 long: shift_for caps it at gate_shift_share, in lengths too)
            s = min(s, *shifted.shift_scores(prior, seen, target, own).values())
        out.append(s)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--weights", type=Path, default=DEFAULT_WEIGHTS)
    ap.add_argument("--data-root", type=Path, default=Path("/tmp/fg/data"))
    ap.add_argument("--split", type=Path, default=Path("pipelines/flightgear_aircraft.json"))
    ap.add_argument("--views", type=int, default=4)
    ap.add_argument("--surface-points", type=int, default=4000)
    ap.add_argument(
        "--noise",
        type=lambda t: tuple(float(v) for v in t.split(",")),
        default=(0.002, 0.02),
        help="jitter std range LO,HI (target lengths), uniform per view",
    )
    ap.add_argument(
        "--lengths",
        type=lambda t: tuple(float(v) for v in t.split(",")),
        default=(7.0, 20.0),
        help="with prior.gate_shift: a view's target length range LO,HI, m (uniform per view; "
        "the shift in target lengths is gate_shift / length)",
    )
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="config override (as --set), e.g. prior.gate_solver=rk4:2")  # fmt: skip
    ap.add_argument("--only", type=int, default=0, help="first N train meshes (0: all)")
    ap.add_argument("--out", type=Path, default=None, help="weights file to write (--weights)")
    ap.add_argument("--json", type=Path, default=None, help="also write the per-view scores")
    ap.add_argument("--dry-run", action="store_true", help="print, write no weights file")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    cfg = load_config(overrides=args.set)
    prior = ShapePrior.load(args.weights, dtype=cfg.prior.dtype, **_settings(cfg))
    gate = PriorGate(
        enabled=True,
        points=cfg.prior.gate_points,
        trim=cfg.prior.gate_trim,
        encoder_points=cfg.prior.encoder_points,
        range_=None,
        solver=cfg.prior.gate_solver,  # the pipeline's gate scores with this solver: so here
    )
    paths = flightgear_split(args.split, args.data_root)["train"]
    if args.only:
        paths = paths[: args.only]
    scoring = gate.flow(prior)  # the prior under the gate's solver, as the pipeline's gate
    scores, names, t0 = [], [], time.perf_counter()
    for i, p in enumerate(paths):
        s = view_scores(scoring, gate, cfg, p, args, i)
        scores += s
        names += [p.name] * len(s)
        print(f"{i + 1}/{len(paths)} {p.name}: {' '.join(f'{v:.2f}' for v in s)}", flush=True)
    v = np.asarray(scores)
    quantiles = {f"{q:g}": float(np.quantile(v, q)) for q in QUANTILES}
    w = load_prior_weights(args.weights)
    record = dict(
        format=GATE_FORMAT,
        quantiles=quantiles,
        views=len(v),
        shapes=len(paths),
        views_per_shape=args.views,
        surface_points=args.surface_points,
        noise=list(args.noise),
        seed=args.seed,
        min=float(v.min()),
        mean=float(v.mean()),
        gate_points=cfg.prior.gate_points,
        gate_trim=cfg.prior.gate_trim,
        encoder_points=cfg.prior.encoder_points,
        **(
            {
                "shift": cfg.prior.gate_shift,
                "shift_share": cfg.prior.gate_shift_share,
                "lengths": list(args.lengths),
            }
            if cfg.prior.gate_shift > 0
            else {}
        ),  # fmt: skip
        solvers=dict(
            gate=cfg.prior.gate_solver, prior=cfg.prior.solver, occupancy=cfg.prior.occupancy_solver
        ),  # fmt: skip
        split=f"{args.split.name} train",
        state_sha256=state_sha(w["model"].state_dict()),
        command="python3 scripts/calibrate_gate.py " + " ".join(argv or sys.argv[1:]),
        seconds=round(time.perf_counter() - t0, 1),
    )
    print(json.dumps(record, indent=1))
    if args.json is not None:
        write_text(args.json, json.dumps(dict(record=record, names=names, scores=scores)))
    if not args.dry_run:
        R, mean, std = w["normalisation"]
        norm = {"R_model_target": R.tolist(), "mean": mean.tolist(), "std": std}
        card = {**w["card"], "gate": record}
        out = args.out or args.weights
        save_prior_weights(out, w["model"], norm, calibration=w["calibration"], card=card)
        print(f"wrote {out}")
    return 0


def _settings(cfg: PipelineConfig) -> dict:
    from hfrecon.prior.shape_prior import settings

    return settings(cfg.prior)


if __name__ == "__main__":
    raise SystemExit(main())
