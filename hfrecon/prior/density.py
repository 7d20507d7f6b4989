"""Exact per-point log-density and decoding through the point flow (model coordinates).

log p(x | z) = log N(y; 0, I) - Delta, with y the end of the density chain and Delta the
accumulated -log|det dy/dx|: each MBN subtracts its constant log-det, each CNF integrates
d Delta/dt = -tr(df/dx) (instantaneous change of variables). The trace is EXACT: the ODE net
propagates the three input tangents forward (`ODENet.forward_with_trace`), never a random probe.

Batch independence. An adaptive solver takes one step sequence for the whole batch, and
torchdiffeq's default error norm is an RMS over all elements, so a hard point among easy ones can
be under-resolved (its error is averaged down by the others) and its value would depend on its
batch. Here the error norm is the MAX over points of each point's RMS error over its 4 state
components (x, y, z, Delta): every accepted step keeps EVERY point's local error estimate within
atol + rtol |state|, exactly the test a solve of that point alone would apply. Sharing a batch can
only make a point's steps smaller (more accurate), never looser, so a query's value differs from
its value in any other batch or chunk by no more than the solver's own error at that tolerance
(tested in tests/test_prior_density.py). Queries are split into deterministic chunks of `chunk`.

Fixed grids ("rk4:5", `solver_options`; the pipeline's default, `prior.solver` and
`prior.occupancy_solver`): the same STEPS steps for every point whatever its batch, so a value
depends on its batch only through float rounding (tests/test_prior_solver.py). The prior was
trained by flow matching (near-straight paths): RK4 with 5 steps (20 evaluations) is as close
to a tight solve as dopri5 at 1e-3 (26-38 evaluations; docs/dev-notes/issue-18-speed-5.md).
"""

from __future__ import annotations

import math
from typing import cast

import torch
from torchdiffeq import odeint

from hfrecon.prior.pointflow import CNF, MovingBatchNorm, PointFlowModel

LOG_2PI = math.log(2.0 * math.pi)


def per_point_max_norm(err: torch.Tensor) -> torch.Tensor:
    """Solver error norm: the worst point's RMS over its (x, y, z, Delta) components."""
    return err.reshape(-1, 4).pow(2).mean(dim=1).sqrt().max()


def std_normal_logpdf(y: torch.Tensor, official_const: bool = False) -> torch.Tensor:
    """log N(y; 0, I) per point, y (M, D); `official_const` adds PointFlow's -D log(2 pi) quirk."""
    d = y.shape[-1]
    const = -0.5 * d * LOG_2PI - (d * LOG_2PI if official_const else 0.0)
    return const - 0.5 * y.pow(2).sum(dim=-1)


FIXED_GRID = ("euler", "midpoint", "heun2", "heun3", "rk4")


def solver_options(method: str) -> tuple[str, dict]:
    """torchdiffeq (method, options) for a solver name: an adaptive one ("dopri5") with the
    per-point max norm, or a fixed grid "NAME:STEPS" (e.g. "rk4:5": STEPS equal steps over the
    CNF's clock). A fixed grid is the same for every point, so a point's value does not depend
    on its batch (by construction; only the float rounding of a matmul's blocking can differ)."""
    name, _, steps = method.partition(":")
    if name not in FIXED_GRID:
        if steps:
            raise ValueError(f"solver {method!r}: only fixed-grid methods take ':STEPS'")
        return method, dict(norm=per_point_max_norm)
    n = int(steps) if steps.isdigit() else 0
    if n < 1:
        raise ValueError(f"solver {method!r}: a fixed grid needs ':STEPS' >= 1, e.g. 'rk4:5'")

    def grid(func, y0, t):  # noqa: ARG001 (torchdiffeq's signature)
        g = torch.linspace(float(t[0]), float(t[-1]), n + 1, dtype=t.dtype)
        g[0], g[-1] = t[0], t[-1]  # the solver asserts the ends are exactly the times asked for
        return g

    return name, dict(grid_constructor=grid)


def _integrate(cnf: CNF, z: torch.Tensor, state: torch.Tensor, reverse: bool, atol, rtol, method):
    """Integrate the augmented state (M, 4) = [x, Delta] over [0, T] (or T -> 0 if reverse);
    a state (M, 3) is x alone (no trace: a fixed grid's positions only, see `decode_points`)."""
    diffeq = cnf.odefunc.diffeq

    def dynamics(t, s):
        c = torch.cat([t.reshape(1).to(s), z])
        if s.shape[1] == 3:
            return diffeq(c, s)
        f, tr = diffeq.forward_with_trace(c, s[:, :3])
        return torch.cat([f, -tr.unsqueeze(1)], dim=1)

    T = cnf.end_time.detach().to(state)
    zero = torch.zeros((), dtype=state.dtype)
    times = torch.stack([T, zero]) if reverse else torch.stack([zero, T])
    method, opts = solver_options(method)
    # odeint returns a tuple only for a tuple state; torchdiffeq is untyped
    out = cast(
        torch.Tensor,
        odeint(dynamics, state, times, atol=atol, rtol=rtol, method=method, options=opts),
    )
    return out[-1]


def _run_chain(model, z, state, reverse, atol, rtol, method, stages=None):
    """Apply the point chain (density order, or inverses in reverse order) to state (M, 4)."""
    chain = list(model.point_cnf.chain)
    for layer in reversed(chain) if reverse else chain:
        if isinstance(layer, MovingBatchNorm):
            x = layer.inverse(state[:, :3]) if reverse else layer(state[:, :3])
            ld = layer.logdet().to(state)
            state = torch.cat([x, state[:, 3:] + (ld if reverse else -ld)], dim=1)
        else:
            state = _integrate(layer, z, state, reverse, atol, rtol, method)
        if stages is not None:
            stages.append(state.clone())
    return state


def _chunked(fn, x: torch.Tensor, chunk: int) -> torch.Tensor:
    """Apply fn to deterministic consecutive chunks of the rows of x and concatenate."""
    if x.shape[0] == 0:
        return x.new_zeros((0, 4))
    return torch.cat([fn(x[i : i + chunk]) for i in range(0, x.shape[0], chunk)], dim=0)


def _prepare(model: PointFlowModel, z, pts) -> tuple[torch.Tensor, torch.Tensor]:
    p = next(model.parameters())
    z = torch.as_tensor(z, dtype=p.dtype).reshape(-1)
    pts = torch.as_tensor(pts, dtype=p.dtype).reshape(-1, 3)
    return z, pts


@torch.no_grad()
def flow_to_gaussian(
    model: PointFlowModel, z, x, *, atol=1e-5, rtol=1e-5, chunk=8192, method="dopri5", stages=None
) -> tuple[torch.Tensor, torch.Tensor]:
    """Density direction: points x (M, 3), latent z (zdim,) -> (y (M, 3), Delta (M,))."""
    z, x = _prepare(model, z, x)

    def one(xc):
        s0 = torch.cat([xc, xc.new_zeros((xc.shape[0], 1))], dim=1)
        return _run_chain(model, z, s0, False, atol, rtol, method, stages)

    out = _chunked(one, x, chunk)
    return out[:, :3], out[:, 3]


@torch.no_grad()
def log_density(
    model: PointFlowModel,
    z,
    x,
    *,
    atol=1e-5,
    rtol=1e-5,
    chunk=8192,
    method="dopri5",
    official_const: bool = False,
) -> torch.Tensor:
    """Exact log p(x | z) per point (M,) in model coordinates."""
    y, delta = flow_to_gaussian(model, z, x, atol=atol, rtol=rtol, chunk=chunk, method=method)
    return std_normal_logpdf(y, official_const) - delta


@torch.no_grad()
def decode(
    model: PointFlowModel, z, w, *, atol=1e-5, rtol=1e-5, chunk=8192, method="dopri5"
) -> tuple[torch.Tensor, torch.Tensor]:
    """Sampling direction x = G(w; z): Gaussian w (M, 3) -> (x (M, 3), log p(x|z) (M,))."""
    z, w = _prepare(model, z, w)

    def one(wc):
        s0 = torch.cat([wc, wc.new_zeros((wc.shape[0], 1))], dim=1)
        return _run_chain(model, z, s0, True, atol, rtol, method)

    out = _chunked(one, w, chunk)
    return out[:, :3], std_normal_logpdf(w) + out[:, 3]


@torch.no_grad()
def decode_points(
    model: PointFlowModel, z, w, *, atol=1e-5, rtol=1e-5, chunk=8192, method="dopri5"
) -> torch.Tensor:
    """The positions x (M, 3) of `decode`, for callers that do not need log p. On a fixed grid
    they are integrated without the trace (about a quarter of the work: the trace never feeds
    back into x, so x is the same); an adaptive solver goes through `decode` (its steps see the
    trace's error too, so dropping it would move x)."""
    if solver_options(method)[0] not in FIXED_GRID:
        return decode(model, z, w, atol=atol, rtol=rtol, chunk=chunk, method=method)[0]
    z, w = _prepare(model, z, w)
    if w.shape[0] == 0:
        return w.new_zeros((0, 3))
    parts = [
        _run_chain(model, z, w[i : i + chunk], True, atol, rtol, method)
        for i in range(0, w.shape[0], chunk)
    ]
    return torch.cat(parts, dim=0)


@torch.no_grad()
def encode_mean(model: PointFlowModel, x) -> torch.Tensor:
    """Deterministic latent: the encoder's mean head for points x (B, N, 3) -> (B, zdim)."""
    p = next(model.parameters())
    was_training = model.training
    model.eval()
    try:
        return model.encode(torch.as_tensor(x, dtype=p.dtype))[0]
    finally:
        model.train(was_training)
