"""Reading a run folder for scoring: its grids, target mask and summary (layout from
hfrecon.io.run_folder), the config the run used, and its log's frames."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hfrecon.errors import ConfigError, InputError
from hfrecon.io import run_folder
from hfrecon.npz import read_npz
from hfrecon.types import Frame, GridSpec

# grids a run folder may hold, in report order; the baselines are added by `evaluate`
RUN_GRIDS = ("hilbert", "prior", "mirror", "counts", "fused")


@dataclass
class RunGrids:
    """The grids of one run folder (`<stem>.fused.npz` + `<stem>.summary.json`)."""

    run_dir: Path
    stem: str
    spec: GridSpec
    grids: dict[str, np.ndarray]  # name -> (nx, ny, nz) float32 in [0, 1]
    target_mask: np.ndarray  # (nx, ny, nz) bool
    summary: dict[str, Any] = field(default_factory=dict)
    T_world_target: np.ndarray | None = None  # the run's a-priori target pose

    @property
    def paths(self) -> run_folder.RunPaths:
        """The run folder's file names."""
        return run_folder.RunPaths(self.run_dir, self.stem)

    @property
    def log_path(self) -> Path | None:
        """The input log named in summary.json, when it names one."""
        return run_folder.logged_input(self.summary)


def find_stem(run_dir: Path) -> str:
    """The stem of the single `<stem>.fused.npz` in a run folder."""
    return run_folder.RunPaths.find(run_dir).stem


def load_run(run_dir: Path) -> RunGrids:
    """Read the grids and summary of a run folder."""
    paths = run_folder.RunPaths.find(Path(run_dir))
    data = read_npz(paths.npz, "grid")
    for key in ("origin", "resolution", "shape", "target_mask"):
        if key not in data:
            raise InputError(f"{paths.npz}: missing key {key!r}")
    try:
        nx, ny, nz = (int(s) for s in np.asarray(data["shape"]).reshape(3))
        shape = (nx, ny, nz)
        spec = GridSpec(
            np.asarray(data["origin"], float).reshape(3), float(data["resolution"]), shape
        )
        mask = np.asarray(data["target_mask"], bool).reshape(shape)
    except (ValueError, TypeError) as e:
        raise InputError(f"{paths.npz}: malformed grid lattice ({e})") from None
    grids = {
        k: np.asarray(data[k], np.float32)
        for k in RUN_GRIDS
        if k in data and np.shape(data[k]) == shape
    }
    T = data.get("T_world_target")
    T = np.asarray(T, np.float64).reshape(4, 4) if T is not None and np.size(T) == 16 else None
    summary = run_folder.read_summary(paths)
    return RunGrids(paths.folder, paths.stem, spec, grids, mask, summary, T)


def default_truth_path(run: RunGrids) -> Path:
    """`<log stem>.truth.npz` beside the log named in the run's summary.json."""
    return run_folder.default_truth_path(run.paths, run.summary)


def run_config(run: RunGrids):
    """The PipelineConfig the run used: summary.json's `config`, else `<stem>.config.toml`.
    A run that records neither, or an invalid one, is a ConfigError (never silent defaults:
    the scores depend on the level, the ranges and the symmetry plane)."""
    from pydantic import ValidationError

    from hfrecon.config import PipelineConfig, read_toml

    if isinstance(run.summary.get("config"), dict):
        data, source = run.summary["config"], run.paths.summary
    elif run.paths.config.exists():
        data, source = read_toml(run.paths.config), run.paths.config
    else:
        raise ConfigError(
            f"{run.run_dir}: the run records no config (no 'config' in "
            f"{run.paths.summary.name}, no {run.paths.config.name}); re-run `hfrecon process`"
        )
    try:
        return PipelineConfig.model_validate(data)
    except ValidationError as e:
        first = e.errors()[0]
        where = ".".join(str(p) for p in first["loc"])
        raise ConfigError(
            f"{source}: the run's config is not valid for this hfrecon ({where}: {first['msg']})"
        ) from None


def log_frames(log: Path, cfg) -> Iterable[Frame]:
    """The frames of a log as the pipeline reads them (the run's input config)."""
    from hfrecon.io.mcap_source import FrameSource

    return FrameSource.from_config(log, cfg.input, getattr(cfg, "sonar", None))
