"""`hfrecon batch`: a campaign of two tiny runs and a junk log through the CLI, on Ray with 2
and 1 workers and in-process: summaries, resume, --force, a failing log, identical grids."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest

from hfrecon.batch import load_campaign
from hfrecon.batch.runner import one_core
from hfrecon.batch.summary import aggregate, lower_is_better
from hfrecon.batch.task import finished
from hfrecon.cli import run
from hfrecon.errors import ConfigError, InputError

REPO = Path(__file__).resolve().parents[1]
LOGS = REPO / "sample_logs"
COMMON = ["output.rerun=false", "output.mcap=false"]


@pytest.fixture(scope="module")
def campaign(tmp_path_factory) -> Path:
    """Two tiny runs (the CI preset; the second with another seed and fewer frames) and a junk
    file that is no log at all."""
    d = tmp_path_factory.mktemp("campaign")
    junk = d / "junk.mcap"
    junk.write_bytes(b"this is not an MCAP file\n" * 10)
    path = d / "campaign.toml"
    path.write_text(
        f"""
[campaign]
logs = "{LOGS}"
pipelines = ["{REPO}/pipelines/default.toml"]
set = {json.dumps(COMMON)}
plots = false

[[run]]
log = "tiny.mcap"
pipelines = ["{REPO}/pipelines/ci.toml"]

[[run]]
log = "tiny.mcap"
name = "tiny-short"
pipelines = ["{REPO}/pipelines/ci.toml"]
set = ["seed=1", "max_frames=20"]

[[run]]
log = "{junk}"
"""
    )
    return path


def _npz(path: Path) -> dict[str, np.ndarray]:
    with np.load(path) as z:
        return {k: z[k] for k in z.files}


def _same_npz(a: Path, b: Path) -> None:
    za, zb = _npz(a), _npz(b)
    assert sorted(za) == sorted(zb)
    for key in za:
        assert np.array_equal(za[key], zb[key]), key


def _summary(out: Path) -> dict:
    return json.loads((out / "campaign.json").read_text())


@pytest.fixture(scope="module")
def two_workers(campaign, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("out") / "c"
    assert run(["batch", str(campaign), "--out", str(out), "--workers", "2"]) == 1  # junk failed
    return out


def test_campaign_writes_runs_and_summary(two_workers):
    s = _summary(two_workers)
    assert s["counts"] == {"runs": 3, "done": 2, "skipped": 0, "failed": 1}
    assert s["failed"] == ["junk"] and s["engine"]["workers"] == 2
    # Ray's default lowers its workers' priority by 15: the runs run at the batch's own
    assert s["engine"]["worker_niceness"] == os.nice(0)
    junk = next(r for r in s["runs"] if r["name"] == "junk")
    assert "not an MCAP file" in junk["error"] and "traceback" not in junk
    assert not (two_workers / "junk").exists()  # nothing half-written left behind
    for name in ("tiny", "tiny-short"):
        assert (two_workers / name / "tiny.fused.npz").is_file()
        report = json.loads((two_workers / name / "tiny.eval.json").read_text())
        assert report["methods"]["fused"]["surface"]["fscore"] > 0.5
    agg = s["aggregate"]["default"]
    assert agg["n"] == 2
    reports = [
        json.loads((two_workers / n / "tiny.eval.json").read_text()) for n in ("tiny", "tiny-short")
    ]
    values = [r["methods"]["fused"]["surface"]["fscore"] for r in reports]
    assert agg["mean"]["fused"]["surface"]["fscore"] == pytest.approx(np.mean(values))
    assert agg["worst"]["fused"]["surface"]["fscore"] == pytest.approx(min(values))
    chamfer = [r["methods"]["fused"]["surface"]["chamfer_m"] for r in reports]
    assert agg["worst"]["fused"]["surface"]["chamfer_m"] == pytest.approx(max(chamfer))
    md = (two_workers / "campaign.md").read_text()
    assert "## default: mean over 2 runs" in md and "| tiny-short | fused |" in md
    assert "junk: " in md


def test_resume_skips_finished_runs(campaign, two_workers):
    npz = two_workers / "tiny" / "tiny.fused.npz"
    stamp = npz.stat().st_mtime_ns
    assert run(["batch", str(campaign), "--out", str(two_workers), "--serial"]) == 1
    s = _summary(two_workers)
    assert s["counts"] == {"runs": 3, "done": 0, "skipped": 2, "failed": 1}
    assert npz.stat().st_mtime_ns == stamp
    # the campaign's mean and worst still cover the skipped runs
    assert s["aggregate"]["default"]["n"] == 2


def test_changed_config_is_not_finished(campaign, two_workers):
    spec = next(r for r in load_campaign(campaign).runs if r.name == "tiny")
    cfg = spec.config()
    assert finished(spec, cfg, two_workers / "tiny") is not None
    # two runs at once: each without a second thread, said in its config (the same bytes)
    stored = json.loads((two_workers / "tiny" / "tiny.summary.json").read_text())["config"]
    assert cfg.output.threads and stored["output"]["threads"] is False
    assert finished(spec, one_core(cfg), two_workers / "tiny") is not None
    cfg.seed = 7
    assert finished(spec, cfg, two_workers / "tiny") is None


def test_force_with_one_worker_gives_identical_grids(campaign, two_workers, tmp_path):
    before = tmp_path / "before"
    for name in ("tiny", "tiny-short"):
        shutil.copytree(two_workers / name, before / name)
    stamp = (two_workers / "tiny" / "tiny.fused.npz").stat().st_mtime_ns
    argv = ["batch", str(campaign), "--out", str(two_workers), "--workers", "1", "--force"]
    assert run(argv) == 1
    s = _summary(two_workers)
    assert s["counts"]["done"] == 2 and s["engine"]["workers"] == 1
    assert (two_workers / "tiny" / "tiny.fused.npz").stat().st_mtime_ns != stamp
    for name in ("tiny", "tiny-short"):
        _same_npz(before / name / "tiny.fused.npz", two_workers / name / "tiny.fused.npz")


def test_same_grids_as_plain_process(two_workers, tmp_path):
    out = tmp_path / "plain"
    argv = ["process", str(LOGS / "tiny.mcap"), "--out", str(out)]
    for p in (
        REPO / "pipelines/default.toml",
        LOGS / "tiny.target.toml",
        REPO / "pipelines/ci.toml",
    ):
        argv += ["--pipeline", str(p)]
    for item in COMMON + ["seed=1", "max_frames=20"]:
        argv += ["--set", item]
    assert run(argv) == 0
    _same_npz(out / "tiny.fused.npz", two_workers / "tiny-short" / "tiny.fused.npz")


def test_folder_campaign_finds_targets_and_truth(tmp_path):
    for name in ("tiny.mcap", "tiny.target.toml", "tiny.truth.npz"):
        (tmp_path / name).symlink_to(LOGS / name)
    (tmp_path / "other.mcap").symlink_to(LOGS / "tiny.mcap")
    c = load_campaign(tmp_path, pipelines=[REPO / "pipelines/ci.toml"], overrides=["seed=3"])
    assert [r.name for r in c.runs] == ["other", "tiny"]
    other, tiny = c.runs
    assert other.truth is None and len(other.pipelines) == 1
    assert tiny.truth == tmp_path / "tiny.truth.npz"
    assert tiny.pipelines[-1].name == "tiny.target.toml" and tiny.overrides == ("seed=3",)
    assert tiny.config().target.size != other.config().target.size  # the target preset applied
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="no logs"):
        load_campaign(tmp_path / "empty")


def test_campaign_file_errors(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[campaign]\nlogz = "x"\n')
    with pytest.raises(ConfigError, match="logz"):
        load_campaign(bad)
    bad.write_text('[[run]]\nlog = "a.mcap"\n[[run]]\nlog = "b/a.mcap"\n')
    with pytest.raises(ConfigError, match="two runs are named 'a'"):
        load_campaign(bad)
    bad.write_text('[[run]]\nlog = "a.mcap"\npresets = ["nope"]\n')
    with pytest.raises(ConfigError, match="no preset 'nope'"):
        load_campaign(bad)
    with pytest.raises(InputError):
        load_campaign(tmp_path / "missing.toml")


def test_presets_multiply_runs(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text(
        '[presets]\ndefault = []\nseed = ["seed.toml"]\n'
        '[[run]]\nlog = "x.mcap"\n[[run]]\nlog = "y.mcap"\npresets = ["seed"]\n'
    )
    runs = load_campaign(path).runs
    assert [(r.name, r.group) for r in runs] == [
        ("x-default", "default"),
        ("x-seed", "seed"),
        ("y-seed", "seed"),
    ]
    assert runs[1].pipelines[-1] == tmp_path / "seed.toml"


def test_aggregate_worst_follows_the_metric_direction():
    def report(name, f, chamfer, fp):
        surface = {"fscore": f, "chamfer_m": chamfer, "pred_points": 10}
        return {
            "run": {"name": name},
            "methods": {"fused": {"surface": surface, "occluded": {"fp_cells": fp}}},
        }

    agg = aggregate({"g": [report("a", 0.9, 0.2, 3), report("b", 0.7, 0.1, 5)]})["g"]
    assert agg["mean"]["fused"]["surface"]["fscore"] == pytest.approx(0.8)
    assert agg["worst"]["fused"]["surface"] == {"fscore": 0.7, "chamfer_m": 0.2}
    assert agg["worst"]["fused"]["occluded"]["fp_cells"] == 5
    assert agg["worst_run"]["fused"]["surface"]["fscore"] == "b"
    assert lower_is_better("surface.seen.chamfer_m") and not lower_is_better("occupancy.roc_auc")


def test_ray_is_imported_only_when_a_campaign_runs_on_it():
    import subprocess
    import sys

    code = (
        "import sys, hfrecon.cli, hfrecon.batch.runner, hfrecon.batch.task, "
        "hfrecon.commands.process;"
        "assert 'ray' not in sys.modules, 'ray imported'"
    )
    subprocess.run([sys.executable, "-c", code], check=True, cwd=REPO)
