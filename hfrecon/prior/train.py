"""Train the shape prior by conditional flow matching (rectified flow) on PointFlow's CNF.

Objective: for a data point x0 (model coordinates), noise eps ~ N(0, I) and s in [0, 1], the
straight path x_s = (1 - s) x0 + s eps has velocity eps - x0. On the CNF's clock t = s T
(density direction: data at t = 0, Gaussian at t = T) the regression target of
`PointFlowModel.velocity(t, x, z)` is (eps - x0) / T. This is simulation-free (no ODE solve per
step, no trace), so it trains on a CPU, and the result is still a CNF whose exact likelihood the
density code computes. T is frozen (it only rescales the clock) and there is no moving batch
norm: the data are normalised by the stored `normalisation` instead.

The encoder sees a partial view (a visible-side subset from a random pass, optionally with its
mirror image across the known symmetry plane y = 0) and the flow is trained on the full shape,
so z has to carry what the sensor did not see. Every random draw of step k comes from seeds
(seed, k), so a run resumed from a checkpoint continues exactly as an uninterrupted run.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from hfrecon.errors import CheckpointError
from hfrecon.prior.dataset import Normalisation, ShapeSet
from hfrecon.prior.recipe import ModelRecipe, PriorRecipe, TrainRecipe


def build_model(recipe: ModelRecipe, seed: int):
    """A fresh PointFlow-compatible model for flow matching (no MBN, frozen T)."""
    from hfrecon.prior.pointflow import PointFlowModel

    torch.manual_seed(seed)
    model = PointFlowModel(
        zdim=recipe.zdim,
        dims=recipe.dims,
        num_blocks=1,
        batch_norm=False,
        use_latent_flow=False,
        deterministic_encoder=recipe.deterministic_encoder,
        time_length=recipe.time_length,
        train_T=True,  # keeps sqrt_end_time in the state dict (PointFlow layout); frozen below
    )
    for cnf in model.point_cnf.cnfs():
        cnf.sqrt_end_time.requires_grad_(False)
    return model


def fast_velocity(model, t: torch.Tensor, x: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
    """model.velocity with one time per point: t (B, N), x (B, N, 3), z (B, zdim) -> (B, N, 3).

    Same formula as ConcatSquashLinear on c = [t, z], but the z part of the gate and hyper-bias
    is computed once per shape and the t part per point (a rank-1 term), so per-point times
    cost no (B, N, 1 + zdim) context tensor."""
    layers = model.point_cnf.cnfs()[0].odefunc.diffeq.layers
    h = x
    tt = t.unsqueeze(-1)  # (B, N, 1)
    for i, layer in enumerate(layers):
        Wg, Wh = layer._hyper_gate.weight, layer._hyper_bias.weight  # (out, 1 + zdim)
        gz = (z @ Wg[:, 1:].t() + layer._hyper_gate.bias).unsqueeze(1)  # (B, 1, out)
        hz = (z @ Wh[:, 1:].t()).unsqueeze(1)
        gate = torch.sigmoid(gz + tt * Wg[:, 0])
        h = layer._layer(h) * gate + hz + tt * Wh[:, 0]
        if i < len(layers) - 1:
            h = torch.tanh(h)
    return h


def encoder_input(
    data: ShapeSet, norm: Normalisation, shapes: np.ndarray, spec: TrainRecipe, rng
) -> np.ndarray:
    """(B, encoder_points, 3) model-coordinate encoder inputs: a random partial view of each
    shape (or the full shape, share `full_share`), plus its mirror image if `mirror_input`."""
    n = spec.encoder_points // 2 if spec.mirror_input else spec.encoder_points
    out = []
    for s in shapes:
        if rng.random() < spec.full_share:
            idx = np.arange(data.points.shape[1])
        else:
            idx = np.flatnonzero(data.views[s, rng.integers(data.views.shape[1])])
            if len(idx) == 0:
                idx = np.arange(data.points.shape[1])
        pts = data.points[s, rng.choice(idx, n, replace=len(idx) < n)].astype(np.float64)
        if spec.mirror_input:
            pts = np.concatenate([pts, pts * np.array([1.0, -1.0, 1.0])])
        out.append(norm.to_model(pts))
    return np.stack(out).astype(np.float32)


def sample_times(kind: str, shape: tuple, gen: torch.Generator) -> torch.Tensor:
    """s in (0, 1) of the given shape (0 = data end, 1 = Gaussian end)."""
    u = torch.rand(shape, generator=gen)
    if kind == "logit_normal":
        return torch.sigmoid(torch.randn(shape, generator=gen))
    if kind == "data_heavy":
        return u * u
    return u


def fm_loss(model, data, norm, spec: TrainRecipe, step: int) -> torch.Tensor:
    """The flow-matching loss of one step's batch (all draws seeded by (seed, step))."""
    rng = np.random.default_rng([spec.seed, step])
    gen = torch.Generator().manual_seed(int(rng.integers(2**62)))
    shapes = rng.choice(len(data), spec.batch_shapes, replace=len(data) < spec.batch_shapes)
    enc = torch.from_numpy(encoder_input(data, norm, shapes, spec, rng))
    idx = rng.integers(0, data.points.shape[1], (len(shapes), spec.points))
    x0 = norm.to_model(data.points[shapes[:, None], idx].astype(np.float64))
    x0 = torch.from_numpy(x0.astype(np.float32))
    eps = torch.randn(x0.shape, generator=gen)
    s = sample_times(spec.time_sampling, x0.shape[:2], gen)
    T = model.point_cnf.cnfs()[0].end_time.detach()
    xs = (1 - s).unsqueeze(-1) * x0 + s.unsqueeze(-1) * eps
    z = model.encode(enc)[0]
    v = fast_velocity(model, s * T, xs, z)
    return ((v - (eps - x0) / T) ** 2).sum(-1).mean()


def lr_at(step: int, spec: TrainRecipe) -> float:
    """Linear warm-up then cosine decay to min_lr_share of lr at `steps`."""
    if step < spec.warmup:
        return spec.lr * (step + 1) / spec.warmup
    frac = min(1.0, (step - spec.warmup) / max(1, spec.steps - spec.warmup))
    return spec.lr * (
        spec.min_lr_share + (1 - spec.min_lr_share) * 0.5 * (1 + math.cos(math.pi * frac))
    )


def save_checkpoint(path: Path, model, opt, step: int, losses: list, recipe: PriorRecipe, norm):
    """Everything a resume needs (tensors and plain containers only), written atomically."""
    from hfrecon.atomic import write_torch

    write_torch(
        path,
        {
            "step": step,
            "model": model.state_dict(),
            "model_config": model.config(),
            "optimizer": opt.state_dict(),
            "losses": [float(v) for v in losses],
            "recipe": recipe.model_dump(mode="json"),
            "normalisation": norm.as_dict(),
        },
    )


def load_checkpoint(path: Path) -> dict:
    """A checkpoint written by save_checkpoint, read with weights_only=True (CheckpointError if
    unreadable or not one)."""
    from hfrecon.prior.checkpoint import read_weights_file

    try:
        ck = read_weights_file(path)
    except CheckpointError as e:
        raise CheckpointError(f"{e}; delete it or drop --resume") from None
    need = {"step", "model", "model_config", "optimizer", "losses"}
    if not isinstance(ck, dict) or not need <= set(ck):
        raise CheckpointError(f"{path}: not a training checkpoint; delete it or drop --resume")
    return ck


def train(
    recipe: PriorRecipe,
    data: ShapeSet,
    norm: Normalisation,
    *,
    resume: bool = False,
    progress=None,
    log=None,
    stop_after: int | None = None,
    val: ShapeSet | None = None,
    val_every: int = 400,
):
    """Run (or resume) training up to recipe.train.steps; returns (model, losses).

    `progress(step, total, loss)` is called every step, `log(str)` at checkpoints; `stop_after`
    ends the run early after that many steps of this call (for tests and time-sliced runs);
    with `val`, quick side-view completion scores are logged every `val_every` steps."""
    from hfrecon.config import PriorConfig
    from hfrecon.prior.completion import quick_val

    decoding = PriorConfig()  # the check decodes at the solver tolerance `process` runs
    spec = recipe.train
    out = Path(spec.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    ckpt_path = out / "checkpoint.pt"
    model = build_model(recipe.model, spec.seed)
    opt = torch.optim.Adam([p for p in model.parameters() if p.requires_grad], lr=spec.lr)
    step, losses = 0, []
    if resume and ckpt_path.is_file():
        ck = load_checkpoint(ckpt_path)
        if ck["model_config"] != model.config():
            raise CheckpointError(f"{ckpt_path}: model config differs from the recipe's")
        model.load_state_dict(ck["model"])
        opt.load_state_dict(ck["optimizer"])
        step, losses = ck["step"], list(ck["losses"])
        if log:
            log(f"resumed at step {step}")
    model.train()
    end = spec.steps if stop_after is None else min(spec.steps, step + stop_after)
    t0 = time.time()
    while step < end:
        for g in opt.param_groups:
            g["lr"] = lr_at(step, spec)
        loss = fm_loss(model, data, norm, spec, step)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), spec.grad_clip)
        opt.step()
        step += 1
        losses.append(float(loss.detach()))
        if progress:
            progress(step, spec.steps, losses[-1])
        if step % spec.checkpoint_every == 0 or step == end:
            save_checkpoint(ckpt_path, model, opt, step, losses, recipe, norm)
            if log:
                recent = np.mean(losses[-spec.checkpoint_every :])
                log(f"step {step}: loss {recent:.4f} ({(time.time() - t0) / 60:.1f} min)")
        if val is not None and log and (step % val_every == 0 or step == end):
            scores = quick_val(
                model,
                val,
                norm,
                encoder_points=spec.encoder_points,
                mirror=spec.mirror_input,
                atol=decoding.atol,
                rtol=decoding.rtol,
                chunk=decoding.chunk,
            )
            log(f"step {step} val: " + " ".join(f"{k} {v:.4f}" for k, v in scores.items()))
    return model, losses


@dataclass(frozen=True)
class TrainingResult:
    """What `train_and_export` wrote."""

    steps: int
    final_loss: float  # mean of the last 50 steps
    weights: Path
    loss_curve: Path


def train_and_export(
    recipe: PriorRecipe,
    *,
    paths: dict[str, list[Path]] | None = None,
    weights: Path | None = None,
    resume: bool = False,
    stop_after: int | None = None,
    on_stage=None,
    progress=None,
    log=None,
) -> TrainingResult:
    """Sample (or read the cached) dataset of the mesh files `paths` (default: the recipe's),
    train or resume, then write the loss curve and the weights file (`weights`, default the
    recipe's `train.weights_out`). `on_stage(text)` is
    called before the dataset is sampled and before training; `progress` and `log` as in `train`."""
    from hfrecon.prior.checkpoint import save_prior_weights
    from hfrecon.prior.dataset import build_dataset
    from hfrecon.prior.plots import plot_losses
    from hfrecon.prior.recipe import data_paths

    spec, dspec = recipe.train, recipe.data
    if on_stage:
        on_stage("sampling the dataset (cached after the first run)")
    sets = build_dataset(
        paths if paths is not None else data_paths(dspec),
        dspec.cache_dir,
        n_points=dspec.points_per_shape,
        n_views=dspec.views_per_shape,
        seed=dspec.seed,
    )
    norm = Normalisation.fit(sets["train"].points)
    if on_stage:
        on_stage("training")
    model, losses = train(
        recipe,
        sets["train"],
        norm,
        resume=resume,
        progress=progress,
        log=log,
        stop_after=stop_after,
        val=sets.get("val"),
    )
    loss_png = Path(spec.out_dir) / "loss.png"
    plot_losses(losses, loss_png)
    weights = Path(weights or spec.weights_out)
    card = {
        "objective": "conditional flow matching (rectified flow), velocity target (eps - x0) / T",
        "steps": len(losses),
        "train_shapes": len(sets["train"]),
        "val_shapes": len(sets["val"]) if "val" in sets else 0,
        "encoder_input": "partial view + mirror (y -> -y)" if spec.mirror_input else "partial",
        "encoder_points": spec.encoder_points,
        "recipe": recipe.model_dump(mode="json"),
    }
    save_prior_weights(weights, model, norm.as_dict(), card=card)
    tail = losses[-50:]
    return TrainingResult(len(losses), sum(tail) / max(1, len(tail)), weights, loss_png)
