"""The seed's three qualitative claims (section 4, Fig. 3), measured on the side-pass sample log
with the default pipeline and `hfrecon evaluate` (issue 7):

1. fused completeness on the unseen part > Hilbert-only (recall of the unseen true surface);
2. fused accuracy on the seen part >= prior-only (precision of the surface on the seen part);
3. fused false positives in the occluded region < Hilbert-only.

Slow (processes the whole log, ~1-2 min on 2 cores). `.ci/quality-gates` runs these on its own
runs: with HFRECON_EVAL_RUNS=<folder holding side_pass/side_pass.eval.json of a default-pipeline
run> the test reads that report instead of processing the log again."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from hfrecon.cli import run

ROOT = Path(__file__).parents[1]
LOG = ROOT / "sample_logs" / "side_pass.mcap"

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def report(tmp_path_factory) -> dict:
    """The eval report of the default pipeline on the side-pass log."""
    given = os.environ.get("HFRECON_EVAL_RUNS")
    if given:
        return json.loads((Path(given) / "side_pass" / "side_pass.eval.json").read_text())
    out = tmp_path_factory.mktemp("seed_claims") / "side_pass"
    argv = ["process", str(LOG), "-p", str(ROOT / "pipelines" / "default.toml"),
            "-p", str(LOG.with_name("side_pass.target.toml")), "--no-rerun", "--no-mcap",
            "--every", "1000000", "--out", str(out)]  # fmt: skip
    assert run(argv) == 0
    assert run(["evaluate", str(out), "--no-plots"]) == 0
    return json.loads((out / "side_pass.eval.json").read_text())


def _get(report: dict, method: str, *path: str) -> float:
    node = report["methods"][method]
    assert "skipped" not in node, f"{method} was not scored: {node['skipped']}"
    for p in path:
        node = node[p]
    return node


def test_claim_1_fused_completes_the_unseen_side_better_than_hilbert(report):
    fused = _get(report, "fused", "surface", "unseen", "recall")
    hilbert = _get(report, "hilbert", "surface", "unseen", "recall")
    assert fused > hilbert, f"unseen recall: fused {fused:.3f} <= Hilbert-only {hilbert:.3f}"


def test_claim_2_fused_is_as_accurate_as_the_prior_on_the_seen_side(report):
    fused = _get(report, "fused", "surface", "seen", "precision")
    prior = _get(report, "prior", "surface", "seen", "precision")
    assert fused >= prior, f"seen precision: fused {fused:.3f} < prior-only {prior:.3f}"


def test_claim_3_fused_has_fewer_occluded_false_positives_than_hilbert(report):
    fused = _get(report, "fused", "occluded", "fp_cells")
    hilbert = _get(report, "hilbert", "occluded", "fp_cells")
    assert fused < hilbert, f"occluded false positives: fused {fused} >= Hilbert-only {hilbert}"
