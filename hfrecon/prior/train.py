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

import json
import math
import os
import time
from pathlib import Path
from typing import Literal

import numpy as np
import torch
from pydantic import BaseModel, ConfigDict, Field

from hfrecon.errors import CheckpointError, ConfigError
from hfrecon.prior.dataset import Normalisation, ShapeSet

WEIGHTS_FORMAT = "hfrecon-prior/1"


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid")


class DataRecipe(_Section):
    split: str = Field("pipelines/flightgear_aircraft.json", description="Train/val split JSON.")
    root: str = Field(
        "/usr/share/games/flightgear/AI/Aircraft",
        description="Folder the split's paths are relative to (flightgear-data-ai package).",
    )
    mesh_folder: str | None = Field(None, description="Train on every mesh under this instead.")
    points_per_shape: int = Field(10000, ge=64, description="Surface samples per shape.")
    views_per_shape: int = Field(16, ge=1, description="Partial views per shape (view 0: side).")
    cache_dir: str = Field("work/prior/cache", description="Where the sampled set is cached.")
    seed: int = Field(0, description="Seed of the surface sampling and views.")


class ModelRecipe(_Section):
    zdim: int = Field(128, ge=1, description="Latent size.")
    dims: list[int] = Field([256, 256, 256], description="Hidden widths of the point ODE net.")
    time_length: float = Field(1.0, gt=0, description="T of the CNF (frozen).")
    deterministic_encoder: bool = Field(True, description="One encoder head (mean only).")


class TrainRecipe(_Section):
    steps: int = Field(4000, ge=1, description="Optimizer steps in total (resume continues).")
    batch_shapes: int = Field(16, ge=1, description="Shapes per step.")
    points: int = Field(1024, ge=1, description="Full-shape points per shape per step (flow).")
    encoder_points: int = Field(1024, ge=8, description="Points fed to the encoder per shape.")
    full_share: float = Field(0.15, ge=0, le=1, description="Share of steps' inputs that are full.")
    mirror_input: bool = Field(True, description="Encoder sees the view plus its mirror image.")
    time_sampling: Literal["uniform", "logit_normal", "data_heavy"] = Field(
        "uniform", description="Distribution of s in [0, 1] (data_heavy: s = u^2)."
    )
    lr: float = Field(1e-3, gt=0, description="Peak Adam learning rate.")
    warmup: int = Field(100, ge=0, description="Linear warm-up steps.")
    min_lr_share: float = Field(0.05, ge=0, le=1, description="Cosine decay floor (share of lr).")
    grad_clip: float = Field(1.0, gt=0, description="Gradient-norm clip.")
    seed: int = Field(0, description="Seed of init and of every step's draws.")
    checkpoint_every: int = Field(200, ge=1, description="Steps between checkpoints.")
    out_dir: str = Field("work/prior/run", description="Checkpoints, log and loss curve.")
    weights_out: str = Field("hfrecon/prior/weights/aircraft.pt", description="Exported weights.")


class PriorRecipe(_Section):
    data: DataRecipe = DataRecipe()
    model: ModelRecipe = ModelRecipe()
    train: TrainRecipe = TrainRecipe()


def load_recipe(path: str | Path | None, overrides: dict | None = None) -> PriorRecipe:
    """The training recipe from a TOML file (sections data, model, train) plus overrides."""
    from pydantic import ValidationError

    from hfrecon.config import _deep_merge, read_toml

    raw = read_toml(Path(path)) if path else {}
    try:
        return PriorRecipe.model_validate(_deep_merge(raw, overrides or {}))
    except ValidationError as e:
        err = e.errors()[0]
        where = ".".join(str(p) for p in err["loc"])
        raise ConfigError(f"{path}: {where}: {err['msg']}") from None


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
    """Everything a resume needs, written atomically."""
    tmp = path.with_name(path.name + ".tmp")
    torch.save(
        {
            "step": step,
            "model": model.state_dict(),
            "model_config": model.config(),
            "optimizer": opt.state_dict(),
            "losses": losses,
            "recipe": recipe.model_dump(),
            "normalisation": norm.as_dict(),
        },
        tmp,
    )
    os.replace(tmp, path)


def load_checkpoint(path: Path) -> dict:
    """A checkpoint written by save_checkpoint (CheckpointError if unreadable)."""
    try:
        return torch.load(path, map_location="cpu", weights_only=False)
    except Exception as e:  # torch raises many types for a bad file
        msg = f"{path}: cannot read checkpoint ({e}); delete it or drop --resume"
        raise CheckpointError(msg) from None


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
            scores = quick_val(model, val, norm, spec)
            log(f"step {step} val: " + " ".join(f"{k} {v:.4f}" for k, v in scores.items()))
    return model, losses


def plot_losses(losses: list[float], path: Path) -> None:
    """Loss curve PNG (raw and smoothed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    y = np.asarray(losses)
    k = max(1, len(y) // 50)
    smooth = np.convolve(y, np.ones(k) / k, mode="valid")
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.plot(np.arange(1, len(y) + 1), y, lw=0.5, alpha=0.4, label="per step")
    ax.plot(np.arange(k, len(y) + 1), smooth, lw=1.5, label=f"mean of {k}")
    ax.set_xlabel("step")
    ax.set_ylabel("flow-matching loss")
    ax.set_yscale("log")
    ax.legend()
    fig.tight_layout()
    tmp = path.with_name(path.stem + ".tmp.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    os.replace(tmp, path)


def export_weights(model, norm: Normalisation, card: dict, path: Path) -> None:
    """The weights file (COMMON.md format): float32 tensors and plain containers only."""
    state = {
        k: v.detach().to(torch.float32).clone() if v.is_floating_point() else v.detach().clone()
        for k, v in model.state_dict().items()
    }
    blob = {
        "format": WEIGHTS_FORMAT,
        "model": model.config(),
        "state_dict": state,
        "normalisation": norm.as_dict(),
        "calibration": {},
        "card": json.loads(json.dumps(card)),
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    torch.save(blob, tmp)
    os.replace(tmp, path)


@torch.no_grad()
def sample_rk4(
    model, z: torch.Tensor, n: int, *, steps: int = 24, temperature: float = 1.0, seed: int = 0
) -> torch.Tensor:
    """Decode n points per latent z (B, zdim) -> (B, n, 3) model coordinates, integrating the
    CNF from t = T (Gaussian) to 0 with fixed-step RK4 (a quick look; the density code's
    adaptive solver is the reference)."""
    gen = torch.Generator().manual_seed(seed)
    x = temperature * torch.randn((z.shape[0], n, 3), generator=gen)
    T = float(model.point_cnf.cnfs()[0].end_time)
    h = -T / steps
    for k in range(steps):
        t = T + k * h
        k1 = model.velocity(t, x, z)
        k2 = model.velocity(t + h / 2, x + h / 2 * k1, z)
        k3 = model.velocity(t + h / 2, x + h / 2 * k2, z)
        k4 = model.velocity(t + h, x + h * k3, z)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


def side_view_inputs(data: ShapeSet, norm: Normalisation, n: int, mirror: bool, seed: int = 0):
    """(S, n, 3) model-coordinate encoder inputs of every shape's side-pass view (view 0)."""
    rng = np.random.default_rng(seed)
    out = []
    for s in range(len(data)):
        idx = np.flatnonzero(data.views[s, 0])
        m = n // 2 if mirror else n
        pts = data.points[s, rng.choice(idx, m, replace=len(idx) < m)].astype(np.float64)
        if mirror:
            pts = np.concatenate([pts, pts * np.array([1.0, -1.0, 1.0])])
        out.append(norm.to_model(pts))
    return torch.from_numpy(np.stack(out).astype(np.float32))


@torch.no_grad()
def quick_val(model, data: ShapeSet, norm: Normalisation, spec: TrainRecipe, n: int = 1024):
    """Side-view completion on `data`: mean F@0.02 / precision / recall of decoded samples
    against the true shape, and F against the other shapes (how much z matters)."""
    from hfrecon.prior.metrics import completion_scores

    was = model.training
    model.eval()
    z = model.encode(side_view_inputs(data, norm, spec.encoder_points, spec.mirror_input))[0]
    x = norm.to_unit(sample_rk4(model, z, n, steps=12).double().numpy())
    model.train(was)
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


def load_weights(path: str | Path):
    """A weights file -> (PointFlowModel in eval mode, Normalisation, the whole blob)."""
    from hfrecon.errors import InputError
    from hfrecon.prior.pointflow import PointFlowModel

    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such weights file")
    try:
        blob = torch.load(path, map_location="cpu", weights_only=True)
        model = PointFlowModel(**blob["model"])
        model.load_state_dict(blob["state_dict"])
    except Exception as e:  # a foreign or truncated file fails in many ways
        raise CheckpointError(f"{path}: not a hfrecon prior weights file ({e})") from None
    return model.eval(), Normalisation.from_dict(blob["normalisation"]), blob


@torch.no_grad()
def complete_unit(
    model,
    norm: Normalisation,
    partial_unit: np.ndarray,
    n: int,
    *,
    encoder_points: int = 512,
    mirror: bool = True,
    temperature: float = 1.0,
    seed: int = 0,
    exact: bool = False,
) -> np.ndarray:
    """Completion samples (n, 3) in the unit-length target frame from a partial cloud (M, 3) in
    the same frame: encode (view + mirror, as trained), decode Gaussian samples."""
    rng = np.random.default_rng(seed)
    m = encoder_points // 2 if mirror else encoder_points
    pts = partial_unit[rng.choice(len(partial_unit), m, replace=len(partial_unit) < m)]
    if mirror:
        pts = np.concatenate([pts, pts * np.array([1.0, -1.0, 1.0])])
    z = model.encode(torch.from_numpy(norm.to_model(pts)[None].astype(np.float32)))[0]
    if exact:
        from hfrecon.prior.density import decode

        gen = torch.Generator().manual_seed(seed)
        w = temperature * torch.randn((n, 3), generator=gen)
        x = decode(model, z[0], w)[0]
    else:
        x = sample_rk4(model, z, n, temperature=temperature, seed=seed)[0]
    return norm.to_unit(x.double().numpy())
