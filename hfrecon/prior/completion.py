"""Completion in the unit-length target frame: encode a partial view (plus its mirror image, as
trained), decode Gaussian samples through the flow. Decoding is `density.decode` (torchdiffeq)
at the solver tolerance the caller passes (the `prior` config's atol/rtol): the one decoder that
`ShapePrior.sample` in `process`, `prior complete` and the training-time check all use."""

from __future__ import annotations

import numpy as np
import torch

from hfrecon.prior.dataset import Normalisation, ShapeSet

MIRROR_Y = np.array([1.0, -1.0, 1.0])


def encoder_view(points: np.ndarray, n: int, mirror: bool, rng: np.random.Generator) -> np.ndarray:
    """(n, 3) encoder input from (M, 3) points: a random subset (n/2 of them plus their mirror
    image across y = 0 if `mirror`), drawn with replacement only when there are too few."""
    m = n // 2 if mirror else n
    pts = points[rng.choice(len(points), m, replace=len(points) < m)].astype(np.float64)
    return np.concatenate([pts, pts * MIRROR_Y]) if mirror else pts


@torch.no_grad()
def decode_unit(
    model,
    z: torch.Tensor,
    n: int,
    *,
    temperature: float,
    seed: int,
    atol: float,
    rtol: float,
    chunk: int,
) -> torch.Tensor:
    """n decoded samples per latent: z (B, zdim) -> (B, n, 3) model coordinates; the Gaussian
    draws are (B, n, 3) from one generator seeded by `seed`."""
    from hfrecon.prior.density import decode

    gen = torch.Generator().manual_seed(seed)
    w = temperature * torch.randn((z.shape[0], n, 3), generator=gen)
    out = [decode(model, z[b], w[b], atol=atol, rtol=rtol, chunk=chunk)[0] for b in range(len(z))]
    return torch.stack(out)


@torch.no_grad()
def complete_unit(
    model,
    norm: Normalisation,
    partial_unit: np.ndarray,
    n: int,
    *,
    encoder_points: int,
    mirror: bool,
    temperature: float,
    seed: int,
    atol: float,
    rtol: float,
    chunk: int,
) -> np.ndarray:
    """Completion samples (n, 3) in the unit-length target frame from a partial cloud (M, 3) in
    the same frame."""
    pts = encoder_view(partial_unit, encoder_points, mirror, np.random.default_rng(seed))
    z = model.encode(torch.from_numpy(norm.to_model(pts)[None].astype(np.float32)))[0]
    x = decode_unit(
        model, z, n, temperature=temperature, seed=seed, atol=atol, rtol=rtol, chunk=chunk
    )
    return norm.to_unit(x[0].double().numpy())


def side_view_inputs(data: ShapeSet, norm: Normalisation, n: int, mirror: bool, seed: int = 0):
    """(S, n, 3) model-coordinate encoder inputs of every shape's side-pass view (view 0)."""
    rng = np.random.default_rng(seed)
    out = []
    for s in range(len(data)):
        view = data.points[s, np.flatnonzero(data.views[s, 0])]
        out.append(norm.to_model(encoder_view(view, n, mirror, rng)))
    return torch.from_numpy(np.stack(out).astype(np.float32))


@torch.no_grad()
def quick_val(
    model,
    data: ShapeSet,
    norm: Normalisation,
    *,
    encoder_points: int,
    mirror: bool,
    atol: float,
    rtol: float,
    chunk: int,
    n: int = 1024,
) -> dict[str, float]:
    """Side-view completion on `data`: mean F@0.02 / precision / recall / Chamfer of decoded
    samples against the true shape, and F against the next shape (how much z matters)."""
    from hfrecon.prior.metrics import completion_scores

    was = model.training
    model.eval()
    try:
        z = model.encode(side_view_inputs(data, norm, encoder_points, mirror))[0]
        x = decode_unit(model, z, n, temperature=1.0, seed=0, atol=atol, rtol=rtol, chunk=chunk)
    finally:
        model.train(was)
    x = norm.to_unit(x.double().numpy())
    own, other = [], []
    for s in range(len(data)):
        own.append(completion_scores(x[s], data.points[s, :4096].astype(np.float64)))
        o = (s + 1) % len(data)
        other.append(completion_scores(x[s], data.points[o, :4096].astype(np.float64))["f@0.02"])
    mean = {k: float(np.mean([d[k] for d in own])) for k in own[0]}
    return {
        "f02": mean["f@0.02"],
        "p02": mean["precision@0.02"],
        "r02": mean["recall@0.02"],
        "cd": mean["chamfer"],
        "f02_other": float(np.mean(other)),
    }
