"""The one configuration tree of a reconstruction run. Every default lives in this package
(`sections.py`, `hilbert.py`, `experts.py`, `fusion.py`, `outputs.py`), with a description;
`pipelines/*.toml` files and `--set section.key=value` overrides change it, in that order."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pydantic import Field, ValidationError

from hfrecon.config.experts import MirrorConfig, PriorConfig
from hfrecon.config.fields import Int
from hfrecon.config.files import _deep_merge, _parse_override, read_toml
from hfrecon.config.files import describe_fields as describe_fields
from hfrecon.config.files import to_toml as to_toml
from hfrecon.config.fusion import FusionConfig
from hfrecon.config.hilbert import HilbertConfig
from hfrecon.config.outputs import MeshConfig, OutputConfig
from hfrecon.config.sections import (
    DetectConfig,
    InputConfig,
    Section,
    SonarConfig,
    TargetConfig,
    WorkspaceConfig,
)
from hfrecon.errors import ConfigError

__all__ = [
    "DetectConfig",
    "FusionConfig",
    "HilbertConfig",
    "InputConfig",
    "MeshConfig",
    "MirrorConfig",
    "OutputConfig",
    "PipelineConfig",
    "PriorConfig",
    "Section",
    "SonarConfig",
    "TargetConfig",
    "WorkspaceConfig",
    "describe_fields",
    "load_config",
    "read_toml",
    "to_toml",
]


class PipelineConfig(Section):
    """Everything a `hfrecon process` run depends on."""

    seed: Int = Field(
        default=0, ge=0, description="Seed of every random choice (same seed, same output)."
    )
    max_frames: Int | None = Field(default=None, ge=1, description="Stop after this many frames.")
    input: InputConfig = InputConfig()
    target: TargetConfig = TargetConfig()
    workspace: WorkspaceConfig = WorkspaceConfig()
    hilbert: HilbertConfig = HilbertConfig()
    prior: PriorConfig = PriorConfig()
    mirror: MirrorConfig = MirrorConfig()
    fusion: FusionConfig = FusionConfig()
    meshing: MeshConfig = MeshConfig()
    output: OutputConfig = OutputConfig()
    sonar: SonarConfig = SonarConfig()
    detect: DetectConfig = DetectConfig()


def load_config(
    pipelines: list[Path] | None = None, overrides: list[str] | None = None
) -> PipelineConfig:
    """Defaults, then each pipeline file in order, then each --set override."""
    data: dict[str, Any] = {}
    for path in pipelines or []:
        data = _deep_merge(data, read_toml(path))
    for item in overrides or []:
        data = _deep_merge(data, _parse_override(item))
    try:
        return PipelineConfig.model_validate(data)
    except ValidationError as e:
        first = e.errors()[0]
        where = ".".join(str(p) for p in first["loc"])
        raise ConfigError(f"config {where}: {first['msg']} ({len(e.errors())} error(s))") from None
