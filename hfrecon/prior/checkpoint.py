"""Load official PointFlow checkpoints (and bare state dicts) into `PointFlowModel`.

Accepted layouts: a flat state dict; the same with DataParallel `.module.` infixes
(`encoder.module.conv1.weight`) or a leading `module.`; `{'model': state_dict, ...}` as the
training scripts save it (`{'epoch', 'model', 'optimizer'}`); float32 or float64. Files are read
ONLY with `torch.load(path, map_location='cpu', weights_only=True)`, so a file that carries a
pickled Python object is refused instead of executed. The architecture is inferred from key names
and shapes (zdim, point-CNF dims and blocks, batch norm, encoder heads, latent flow) and checked
against the model it builds; anything that does not fit is one CheckpointError naming the keys.
A checkpoint trained with a fixed T (PointFlow's train_T off) stores no `sqrt_end_time`, so T
cannot be read from it: such a model gets PointFlow's default T = 0.5 (hfrecon weights files
carry the config, T included, and are unaffected).

This module owns the hfrecon weights file: `WEIGHTS_FORMAT`, `DEFAULT_WEIGHTS`, its one writer
`save_prior_weights` and its one loader `load_prior_weights`.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import numpy as np
import torch

from hfrecon.atomic import json_default, write_torch
from hfrecon.errors import CheckpointError, OutputError
from hfrecon.prior.pointflow import PointFlowModel

WEIGHTS_FORMAT = "hfrecon-prior/1"
DEFAULT_WEIGHTS = Path(__file__).parent / "weights" / "aircraft.pt"
# how torch's weights-only unpickler names the global it refused (two wordings across versions)
_GLOBAL = re.compile(r"(?:Unsupported global: GLOBAL|unsupported GLOBAL) ([\w.]+)")
_LAYER = re.compile(
    r"^(point_cnf|latent_cnf)\.chain\.(\d+)\.odefunc\.diffeq\.layers\.(\d+)\._layer\.weight$"
)


def read_weights_file(path: str | Path) -> object:
    """torch.load(weights_only=True); pickled objects or unreadable files -> CheckpointError."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such weights file")
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # torch raises UnpicklingError, RuntimeError, EOFError... for bad files
        text = str(e)
        glob = _GLOBAL.search(text)
        if glob:
            raise CheckpointError(
                f"{path}: refusing to load: the file contains pickled Python objects "
                f"({glob.group(1)}), "
                "not only tensors and plain containers; re-save it as a plain state dict"
            ) from None
        detail = text.split("WeightsUnpickler error:", 1)[-1].strip().splitlines()
        msg = detail[0] if detail and detail[0] else type(e).__name__
        raise CheckpointError(f"{path}: not a readable torch weights file ({msg})") from None


def extract_state_dict(obj: object, source: str = "checkpoint") -> dict[str, torch.Tensor]:
    """The model state dict inside a loaded checkpoint, with `.module.` infixes removed."""
    if isinstance(obj, dict) and "format" in obj and isinstance(obj.get("state_dict"), dict):
        obj = obj["state_dict"]  # an hfrecon weights file ('model' is its config there)
    elif isinstance(obj, dict) and isinstance(obj.get("model"), dict):
        obj = obj["model"]
    elif isinstance(obj, dict) and isinstance(obj.get("state_dict"), dict):
        obj = obj["state_dict"]
    if not isinstance(obj, dict) or not obj:
        raise CheckpointError(
            f"{source}: no state dict found (expected tensors or {{'model': ...}})"
        )
    sd = {}
    for k, v in obj.items():
        if not isinstance(k, str) or not isinstance(v, torch.Tensor):
            raise CheckpointError(f"{source}: entry {k!r} is not a named tensor; not a state dict")
        k = k.removeprefix("module.").replace(".module.", ".")
        sd[k] = v
    return sd


def _layer_widths(sd: dict, flow: str) -> dict[int, list[tuple[int, int]]]:
    """Chain index -> [(out, in) of each ODE-net layer] for the CNFs of `flow`."""
    blocks: dict[int, dict[int, tuple[int, int]]] = {}
    for k, v in sd.items():
        m = _LAYER.match(k)
        if m and m.group(1) == flow and v.dim() == 2:
            blocks.setdefault(int(m.group(2)), {})[int(m.group(3))] = tuple(v.shape)
    return {i: [layers[j] for j in sorted(layers)] for i, layers in sorted(blocks.items())}


def _flow_config(sd: dict, flow: str, source: str) -> tuple[list[int], int, bool, int]:
    """(hidden dims, num_blocks, batch_norm, input dim) of one flow chain."""
    widths = _layer_widths(sd, flow)
    if not widths:
        raise CheckpointError(f"{source}: no {flow} ODE-net layers found; not a PointFlow model")
    shapes = list(widths.values())
    if any(s != shapes[0] for s in shapes):
        raise CheckpointError(f"{source}: {flow} blocks have different layer widths: {shapes}")
    hidden = [out for out, _ in shapes[0][:-1]]
    batch_norm = f"{flow}.chain.0.running_mean" in sd
    return hidden, len(widths), batch_norm, shapes[0][0][1]


def infer_config(sd: dict[str, torch.Tensor], source: str = "checkpoint") -> dict:
    """PointFlowModel kwargs implied by a (de-infixed) PointFlow state dict."""
    deterministic = "encoder.fc3.weight" in sd
    head = "encoder.fc3.weight" if deterministic else "encoder.fc3_m.weight"
    if head not in sd:
        raise CheckpointError(f"{source}: no encoder head ({head}); not a PointFlow model")
    zdim = int(sd[head].shape[0])
    dims, num_blocks, batch_norm, input_dim = _flow_config(sd, "point_cnf", source)
    cfg = dict(
        zdim=zdim,
        dims=dims,
        num_blocks=num_blocks,
        batch_norm=batch_norm,
        deterministic_encoder=deterministic,
        input_dim=input_dim,
        train_T=any(k.endswith("sqrt_end_time") for k in sd if k.startswith("point_cnf.")),
        use_latent_flow=any(k.startswith("latent_cnf.") for k in sd),
        latent_dims=None,
    )
    if cfg["use_latent_flow"]:
        ldims, lblocks, lbn, _ = _flow_config(sd, "latent_cnf", source)
        if lbn != batch_norm:
            raise CheckpointError(
                f"{source}: batch norm is {'on' if batch_norm else 'off'} in the point flow but "
                f"{'on' if lbn else 'off'} in the latent flow; PointFlow uses one flag for both"
            )
        cfg.update(latent_dims=ldims, latent_num_blocks=lblocks)
    return cfg


def check_fit(model: torch.nn.Module, sd: dict[str, torch.Tensor], source: str) -> None:
    """Raise CheckpointError listing missing/unexpected keys and shape mismatches, if any."""
    own = model.state_dict()
    missing = sorted(set(own) - set(sd))
    unexpected = sorted(set(sd) - set(own))
    shapes = [
        f"{k} {tuple(sd[k].shape)} vs model {tuple(own[k].shape)}"
        for k in sorted(set(own) & set(sd))
        if sd[k].shape != own[k].shape
    ]
    problems = []
    for label, items in (("missing", missing), ("unexpected", unexpected), ("shape", shapes)):
        if items:
            more = f" (+{len(items) - 5} more)" if len(items) > 5 else ""
            problems.append(f"{label}: {', '.join(items[:5])}{more}")
    if problems:
        raise CheckpointError(f"{source} does not fit the model it implies: {'; '.join(problems)}")


def model_from_state_dict(
    sd: dict[str, torch.Tensor],
    config: dict | None = None,
    *,
    dtype=torch.float32,
    source: str = "checkpoint",
) -> PointFlowModel:
    """Build a PointFlowModel (config given or inferred), check keys/shapes and load the weights."""
    cfg = infer_config(sd, source) if config is None else dict(config)
    try:
        model = PointFlowModel(**cfg)
    except TypeError as e:
        raise CheckpointError(f"{source}: bad model config {cfg}: {e}") from None
    model = model.to(dtype)
    check_fit(model, sd, source)
    model.load_state_dict(sd)
    return model.eval()


def load_pointflow_checkpoint(path: str | Path, *, dtype=torch.float32) -> PointFlowModel:
    """An official PointFlow checkpoint file -> PointFlowModel in eval mode."""
    sd = extract_state_dict(read_weights_file(path), str(path))
    return model_from_state_dict(sd, dtype=dtype, source=str(path))


def resolve_weights(weights: str | Path) -> Path:
    """The weights file a setting names: 'default' is the shipped aircraft prior."""
    if str(weights) != "default":
        return Path(weights)
    if not DEFAULT_WEIGHTS.is_file():
        raise CheckpointError(
            f"default prior weights missing at {DEFAULT_WEIGHTS}; train them (hfrecon prior "
            "train) or set prior.weights to a weights file"
        )
    return DEFAULT_WEIGHTS


def parse_normalisation(d: Any, source: str) -> tuple[np.ndarray, np.ndarray, float]:
    """(R_model_target (3,3), mean (3,), std) from a `normalisation` dict, checked."""
    try:
        R = np.asarray(d["R_model_target"], np.float64).reshape(3, 3)
        mean = np.asarray(d["mean"], np.float64).reshape(3)
        std = float(d["std"])
    except (KeyError, TypeError, ValueError) as e:
        raise CheckpointError(
            f"{source}: normalisation needs R_model_target (3x3), mean (3) and std ({e})"
        ) from None
    if not (np.all(np.isfinite(R)) and np.all(np.isfinite(mean)) and np.isfinite(std) and std > 0):
        raise CheckpointError(f"{source}: normalisation has non-finite values or std <= 0")
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
        raise CheckpointError(f"{source}: normalisation R_model_target is not a rotation")
    return R, mean, std


def save_prior_weights(
    path: str | Path, model: PointFlowModel, normalisation: dict, *, calibration=None, card=None
) -> None:
    """Write the hfrecon weights file atomically: tensors and plain containers only, so that
    `torch.load(weights_only=True)` reads it."""
    path = Path(path)
    R, mean, std = parse_normalisation(normalisation, str(path))
    plain = {"R_model_target": R.tolist(), "mean": mean.tolist(), "std": std}  # no numpy scalars
    try:
        blob = {
            "format": WEIGHTS_FORMAT,
            "model": model.config(),
            "state_dict": {k: v.detach().cpu().clone() for k, v in model.state_dict().items()},
            "normalisation": plain,
            # a JSON round trip leaves plain containers (no numpy scalars, paths or tuples)
            "calibration": json.loads(json.dumps(dict(calibration or {}), default=json_default)),
            "card": json.loads(json.dumps(dict(card or {}), default=json_default)),
        }
    except TypeError as e:
        raise OutputError(f"{path}: calibration and card must be plain JSON data ({e})") from None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise OutputError(f"{path.parent}: cannot create folder ({e.strerror})") from None
    write_torch(path, blob)


def load_prior_weights(path: str | Path, *, dtype=torch.float32, normalisation=None) -> dict:
    """An hfrecon weights file, or an official PointFlow checkpoint plus a given normalisation,
    -> {'model', 'normalisation': (R, mean, std), 'calibration': dict, 'card': dict}."""
    src = str(path)
    obj = read_weights_file(path)
    if isinstance(obj, dict) and "format" in obj:
        if obj["format"] != WEIGHTS_FORMAT:
            raise CheckpointError(
                f"{src}: weights format {obj['format']!r}, expected {WEIGHTS_FORMAT}"
            )
        if not isinstance(obj.get("model"), dict):
            raise CheckpointError(f"{src}: 'model' must be the model config dict")
        sd = extract_state_dict(obj.get("state_dict"), src)
        model = model_from_state_dict(sd, obj["model"], dtype=dtype, source=src)
        norm = normalisation if normalisation is not None else obj.get("normalisation")
        cal, card = obj.get("calibration") or {}, obj.get("card") or {}
    else:
        if normalisation is None:
            raise CheckpointError(
                f"{src} is a PointFlow checkpoint without normalisation: pass normalisation="
                "{'R_model_target', 'mean', 'std'} (its training set's mean/std)"
            )
        model = model_from_state_dict(extract_state_dict(obj, src), dtype=dtype, source=src)
        norm, cal, card = normalisation, {}, {"source": "PointFlow checkpoint", "file": src}
    return dict(
        model=model, normalisation=parse_normalisation(norm, src), calibration=cal, card=card
    )
