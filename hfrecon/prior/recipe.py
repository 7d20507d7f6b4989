"""The shape prior's training recipe (`hfrecon prior train -p pipelines/prior-aircraft.toml`):
sections data, model and train, validated by pydantic; and the mesh files it names."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

from hfrecon.errors import ConfigError

MESHES_HINT = (
    "the FlightGear meshes come from the Debian package flightgear-data-ai: "
    "`apt-get download flightgear-data-ai && dpkg -x flightgear-data-ai_*.deb DIR`, "
    "then pass --data-root DIR (or set data.root in the recipe)"
)


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid")


class DataRecipe(_Section):
    split: str = Field(
        default="pipelines/flightgear_aircraft.json", description="Train/val split JSON."
    )
    root: str | None = Field(
        default=None,
        description="Where the split's meshes live: the folder flightgear-data-ai was unpacked "
        "into (or / where it is installed), or its AI/Aircraft folder itself.",
    )
    mesh_folder: str | None = Field(
        default=None, description="Train on every mesh under this instead."
    )
    points_per_shape: int = Field(default=10000, ge=64, description="Surface samples per shape.")
    views_per_shape: int = Field(
        default=16, ge=1, description="Partial views per shape (view 0: side)."
    )
    cache_dir: str = Field(
        default="work/prior/cache", description="Where the sampled set is cached."
    )
    seed: int = Field(default=0, description="Seed of the surface sampling and views.")


class ModelRecipe(_Section):
    zdim: int = Field(default=128, ge=1, description="Latent size.")
    dims: list[int] = Field(
        default=[256, 256, 256], description="Hidden widths of the point ODE net."
    )
    time_length: float = Field(default=1.0, gt=0, description="T of the CNF (frozen).")
    deterministic_encoder: bool = Field(default=True, description="One encoder head (mean only).")


class TrainRecipe(_Section):
    steps: int = Field(
        default=4000, ge=1, description="Optimizer steps in total (resume continues)."
    )
    batch_shapes: int = Field(default=16, ge=1, description="Shapes per step.")
    points: int = Field(
        default=1024, ge=1, description="Full-shape points per shape per step (flow)."
    )
    encoder_points: int = Field(
        default=1024, ge=8, description="Points fed to the encoder per shape."
    )
    full_share: float = Field(
        default=0.15, ge=0, le=1, description="Share of steps' inputs that are full."
    )
    mirror_input: bool = Field(
        default=True, description="Encoder sees the view plus its mirror image."
    )
    time_sampling: Literal["uniform", "logit_normal", "data_heavy"] = Field(
        default="uniform", description="Distribution of s in [0, 1] (data_heavy: s = u^2)."
    )
    lr: float = Field(default=1e-3, gt=0, description="Peak Adam learning rate.")
    warmup: int = Field(default=100, ge=0, description="Linear warm-up steps.")
    min_lr_share: float = Field(
        default=0.05, ge=0, le=1, description="Cosine decay floor (share of lr)."
    )
    grad_clip: float = Field(default=1.0, gt=0, description="Gradient-norm clip.")
    seed: int = Field(default=0, description="Seed of init and of every step's draws.")
    checkpoint_every: int = Field(default=200, ge=1, description="Steps between checkpoints.")
    out_dir: str = Field(default="work/prior/run", description="Checkpoints, log and loss curve.")
    weights_out: str = Field(
        default="hfrecon/prior/weights/aircraft.pt", description="Exported weights."
    )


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


def data_paths(data: DataRecipe) -> dict[str, list[Path]]:
    """The `train` and `val` mesh files the recipe's data section names (all present)."""
    from hfrecon.prior.dataset import flightgear_split, folder_split

    if data.mesh_folder:
        return folder_split(data.mesh_folder)
    if not data.root:
        raise ConfigError(f"prior train needs data.root (or data.mesh_folder): {MESHES_HINT}")
    return flightgear_split(data.split, data.root, hint=MESHES_HINT)
