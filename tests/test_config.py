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


def _leaves(node, prefix=""):
    for key, value in node.items():
        if isinstance(value, dict):
            yield from _leaves(value, f"{prefix}{key}.")
        else:
            yield f"{prefix}{key}", value


@pytest.mark.parametrize("path", PRESETS, ids=lambda p: p.name)
def test_every_preset_validates_and_sets_what_it_states(path):
    cfg = load_config([PIPELINES / "default.toml", path])
    stated = dict(_leaves(read_toml(path)))
    assert stated, f"{path.name} states nothing"
    for key, value in stated.items():
        node = cfg
        for part in key.split("."):
            node = getattr(node, part)
        got = list(node) if isinstance(node, tuple | list) else node
        assert got == value, f"{path.name}: {key} = {value!r} resolved to {node!r}"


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
    cfg = load_config(
        overrides=['fusion.experts=["hilbert", "mirror"]', "workspace.resolution=0.2"]
    )
    out = tmp_path / "run.toml"
    out.write_text(to_toml(cfg))
    assert PipelineConfig.model_validate(read_toml(out)) == cfg


def test_deep_merge_keeps_untouched_keys():
    assert _deep_merge({"a": {"x": 1, "y": 2}}, {"a": {"y": 3}}) == {"a": {"x": 1, "y": 3}}


def test_fusion_rule_and_experts_are_the_registrys():
    from typing import get_args

    from hfrecon.fusion import EXPERTS, RULES, ExpertName, RuleName

    assert set(get_args(RuleName)) == set(RULES)
    assert set(get_args(ExpertName)) == set(EXPERTS)


@pytest.mark.parametrize("section", ["prior", "mirror"])
def test_removed_enabled_flags_say_what_replaced_them(section):
    with pytest.raises(ConfigError, match=rf"{section}.enabled was removed: fusion.experts"):
        load_config(overrides=[f"{section}.enabled=false"])


@pytest.mark.parametrize(
    "override, match",
    [
        ("target.size=[-1, 1, 1]", "target.size.0: Input should be greater than 0"),
        ("target.size=[0, 0, 0]", "target.size.0: Input should be greater than 0"),
        ("target.center=[nan, 0, 0]", "target.center.0: Input should be a finite number"),
        ("target.center=[0, inf, 0]", "target.center.1: Input should be a finite number"),
        ("target.rpy_deg=[0, 0, -inf]", "target.rpy_deg.2: Input should be a finite number"),
        ("target.symmetry_normal=[0, 0, 0]", "normal must not be zero"),
        ("seed=-1", "seed: Input should be greater than or equal to 0"),
        ("hilbert.length_scale_full=[[1, 0], [0, 1, 0], [0, 0, 1]]", "3x3 matrix"),
        ("hilbert.length_scale_full=[[1, 2, 0], [0, 1, 0], [0, 0, 1]]", "symmetric"),
        ("hilbert.length_scale_full=[[1, 0, 0], [0, -1, 0], [0, 0, 1]]", "positive definite"),
        ("workspace.resolution=inf", "workspace.resolution: Input should be a finite number"),
        ("workspace.resolution=nan", "workspace.resolution: Input should be a finite number"),
        ("workspace.resolution=true", "expected a number, got bool"),
        ("workspace.min_range=50", "min_range 50.0 must be below max_range 40.0"),
        ("output.every=true", "output.every: Input should be a valid integer"),
        ("output.every=2.5", "output.every: Input should be a valid integer"),
        ("output.rerun=1", "output.rerun: Input should be a valid boolean"),
        ("fusion.rule=max", "'product', 'poe', 'poe_x_prior' or 'counts_x_fused'"),
        ('fusion.experts=["hilbert", "prior", "prior"]', "lists an expert twice"),
        ('fusion.experts=["hilbert", "octomap"]', "fusion.experts.1"),
        ("fusion.experts=[]", "at least 1 item"),
        ("workspace.max_memory_gb=0", "max_memory_gb: Input should be greater than 0"),
    ],
)
def test_bad_values_are_one_line_errors_at_the_boundary(override, match):
    with pytest.raises(ConfigError, match=match) as e:
        load_config(overrides=[override])
    assert "\n" not in str(e.value)


@pytest.mark.parametrize("name", ["../x", "/abs", "a/b", "..", ".hidden", "", "a\\b", " x"])
def test_output_name_is_a_file_stem(name):
    with pytest.raises(ConfigError, match="is not a file stem"):
        load_config(overrides=[f"output.name={name!r}".replace("'", '"')])


def test_output_name_that_is_a_stem_passes():
    assert load_config(overrides=['output.name="dive_2-b"']).output.name == "dive_2-b"


def test_target_has_no_default_box():
    t = PipelineConfig().target
    assert t.center is None and t.size is None and not t.given
    assert load_config(overrides=["target.center=[1, 2, 3]", "target.size=[1, 1, 1]"]).target.given


def test_pipeline_folder_is_a_one_line_error(tmp_path):
    with pytest.raises(ConfigError, match="is a folder, not a pipeline file"):
        load_config([tmp_path])
