from pathlib import Path

import pytest

from hfrecon.config import PipelineConfig, _deep_merge, load_config, read_toml, to_toml
from hfrecon.errors import ConfigError

PIPELINES = Path(__file__).parents[1] / "pipelines"


def test_default_toml_states_exactly_the_defaults():
    assert load_config([PIPELINES / "default.toml"]) == PipelineConfig()


# training recipes (a [train] table) are read by `hfrecon prior train`, campaigns (a [campaign]
# table) by `hfrecon batch`; neither by the pipeline
SKIP = {"train", "campaign"}
PRESETS = [p for p in sorted(PIPELINES.glob("*.toml")) if not SKIP & read_toml(p).keys()]


def test_presets_are_found():
    assert {"default.toml", "hilbert-only.toml"} <= {p.name for p in PRESETS}


@pytest.mark.parametrize("path", PRESETS, ids=lambda p: p.name)
def test_every_preset_validates(path):
    load_config([PIPELINES / "default.toml", path])


def test_set_overrides_parse_as_toml_values():
    cfg = load_config(
        overrides=["hilbert.neighbours=12", "target.center=[1, 2, 3]", "fusion.rule=poe"]
    )
    assert cfg.hilbert.neighbours == 12
    assert cfg.target.center == (1.0, 2.0, 3.0)
    assert cfg.fusion.rule == "poe"


def test_later_sources_win(tmp_path):
    a = tmp_path / "a.toml"
    a.write_text("[hilbert]\nneighbours = 4\nepochs = 3\n")
    b = tmp_path / "b.toml"
    b.write_text("[hilbert]\nneighbours = 6\n")
    cfg = load_config([a, b], ["hilbert.epochs=5"])
    assert (cfg.hilbert.neighbours, cfg.hilbert.epochs) == (6, 5)


@pytest.mark.parametrize(
    "override, match",
    [
        ("hilbert.neighbours=0", "hilbert.neighbours"),
        ("hilbert.nieghbours=3", "hilbert.nieghbours"),
        ("nosuchsection.x=1", "nosuchsection"),
        ("novalue", "section.key=value"),
    ],
)
def test_bad_overrides_are_one_line_errors(override, match):
    with pytest.raises(ConfigError, match=match) as e:
        load_config(overrides=[override])
    assert "\n" not in str(e.value)


def test_bad_pipeline_files(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[hilbert\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config([bad])
    with pytest.raises(ConfigError, match="no such pipeline file"):
        load_config([tmp_path / "missing.toml"])


def test_resolved_config_round_trips_through_toml(tmp_path):
    cfg = load_config(overrides=["prior.enabled=false", "workspace.resolution=0.2"])
    out = tmp_path / "run.toml"
    out.write_text(to_toml(cfg))
    assert PipelineConfig.model_validate(read_toml(out)) == cfg


def test_deep_merge_keeps_untouched_keys():
    assert _deep_merge({"a": {"x": 1, "y": 2}}, {"a": {"y": 3}}) == {"a": {"x": 1, "y": 3}}
