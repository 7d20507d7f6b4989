"""pipelines/sgd.toml, the SGD Hilbert map (the default until the twelfth pass, issue 16), for
the tests that pin the SGD path: they test the same code with that configuration explicitly."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from hfrecon.config import HilbertConfig, PipelineConfig, load_config
from hfrecon.config.files import read_toml

SGD_TOML = Path(__file__).resolve().parents[1] / "pipelines" / "sgd.toml"
SGD_HILBERT: dict[str, Any] = read_toml(SGD_TOML)["hilbert"]


def sgd_hilbert(**overrides: Any) -> HilbertConfig:
    """The SGD map's HilbertConfig, with `overrides`."""
    return HilbertConfig(**(SGD_HILBERT | overrides))


def sgd_config(*overrides: str) -> PipelineConfig:
    """The whole pipeline with pipelines/sgd.toml, then `--set` style `overrides`."""
    return load_config([SGD_TOML], list(overrides))
