"""Cost of one training step: flow matching vs PointFlow's maximum likelihood, same model/batch.

    python3 scripts/bench_prior_objective.py [--shapes 4] [--points 256] [--repeats 2]

Maximum likelihood = exact log p(x | z) (dopri5, atol = rtol = 1e-5, exact trace) and backprop
through the solver, as PointFlow's reconstruction term needs; flow matching = one velocity
evaluation per point and its backprop. Prints seconds per step and the ratio (same process).
"""

from __future__ import annotations

import argparse
import time
from typing import cast

import numpy as np
import torch
from torchdiffeq import odeint

from hfrecon.prior.dataset import Normalisation, ShapeSet
from hfrecon.prior.density import per_point_max_norm, std_normal_logpdf
from hfrecon.prior.recipe import ModelRecipe, TrainRecipe
from hfrecon.prior.train import build_model, fm_loss


def ml_loss(model, x, enc, atol=1e-5):
    """Negative mean exact log-likelihood of x (B, N, 3) given encoder inputs (B, M, 3)."""
    z = model.encode(enc)[0]
    cnf = model.point_cnf.cnfs()[0]
    diffeq = cnf.odefunc.diffeq
    total = torch.zeros(())
    nfe = 0
    for b in range(x.shape[0]):

        def f(t, s, zb=z[b]):
            nonlocal nfe
            nfe += 1
            out, tr = diffeq.forward_with_trace(torch.cat([t.reshape(1), zb]), s[:, :3])
            return torch.cat([out, -tr[:, None]], 1)

        s0 = torch.cat([x[b], torch.zeros(x.shape[1], 1)], 1)
        times = torch.stack([torch.zeros(()), cnf.end_time])
        sT = cast(
            torch.Tensor,
            odeint(f, s0, times, atol=atol, rtol=atol, options=dict(norm=per_point_max_norm)),
        )[-1]
        total = total - (std_normal_logpdf(sT[:, :3]) - sT[:, 3]).mean()
    return total / x.shape[0], nfe


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--shapes", type=int, default=4)
    ap.add_argument("--points", type=int, default=256)
    ap.add_argument("--repeats", type=int, default=2)
    args = ap.parse_args()
    torch.set_num_threads(1)
    rng = np.random.default_rng(0)
    pts = (rng.normal(0, 0.2, (8, 2048, 3)) * [1, 0.8, 0.2]).astype(np.float32)
    data = ShapeSet(pts, rng.random((8, 4, 2048)) < 0.4, [str(i) for i in range(8)])
    norm = Normalisation.fit(pts)
    spec = TrainRecipe(batch_shapes=args.shapes, points=args.points, encoder_points=512)
    model = build_model(ModelRecipe(), 0)
    x = torch.from_numpy(norm.to_model(pts[: args.shapes, : args.points]).astype(np.float32))
    enc = torch.from_numpy(norm.to_model(pts[: args.shapes, :512]).astype(np.float32))
    t_fm, t_ml = [], []
    for r in range(args.repeats):
        t0 = time.perf_counter()
        fm_loss(model, data, norm, spec, r).backward()
        t_fm.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        loss, nfe = ml_loss(model, x, enc)
        loss.backward()
        t_ml.append(time.perf_counter() - t0)
    fm, ml = min(t_fm), min(t_ml)
    print(f"batch {args.shapes} shapes x {args.points} points, zdim 128, dims 256-256-256")
    print(f"flow matching step      {fm:8.3f} s")
    print(f"max-likelihood step     {ml:8.3f} s  ({nfe} function evals at init)")
    print(f"ratio ML / FM           {ml / fm:8.1f}x")


if __name__ == "__main__":
    main()
