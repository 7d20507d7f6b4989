"""The seed's three qualitative claims (section 4, Fig. 3), measured on the side-pass sample log
with `hfrecon evaluate` (issue 7):

1. fused completeness on the unseen part > Hilbert-only (recall of the unseen true surface);
2. fused accuracy on the seen part >= prior-only (precision of the surface on the seen part);
3. fused false positives in the occluded region < Hilbert-only.

Each claim is tested on the default pipeline (Hilbert + mirror by PoE, times the flow prior) and
on the seed's own method (pipelines/seed.toml: the Hadamard product of Hilbert map and prior).
Measured (docs/fusion.md): the default holds 1 and 2 but not 3 (its completion of the never-seen
side puts cells there that miss the one-cell-wide true band, while our Hilbert map stays exactly
0.5, unknown, where it saw nothing). Since the Hilbert-only grid is calibrated
(`hilbert.temperature` 4, issue 16 seventh pass; the products read the map untempered through
`fusion.hilbert_weight` 4) the seed's product holds 1 and 2 but not 3: its unseen recall 0.159 >
Hilbert-only 0.087 (at T = 1 the product could not beat P_h, since P_h * P_g <= P_h), and both
have 0 occluded false positives, so 3 (strictly fewer) cannot hold (pipelines/seed.toml since the
eleventh pass: no gate, `prior.mass` 0.95; before, 0.151 > 0.087; docs/fusion.md). The failing
cases are strict xfails: they keep their assertions, and CI fails the day one of them starts to
hold.

Slow (processes the whole log, ~1-2 min on 2 cores). `.ci/quality-gates` runs these on its own
runs: with HFRECON_EVAL_RUNS=<folder holding side_pass/side_pass.eval.json (default pipeline) and
side_pass_seed/side_pass.eval.json (pipelines/seed.toml)> the tests read those reports instead of
processing the log again."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from hfrecon.cli import run
from hfrecon.config import load_config
from hfrecon.run import reconstruct

ROOT = Path(__file__).parents[1]
LOG = ROOT / "sample_logs" / "side_pass.mcap"

pytestmark = pytest.mark.slow


RUNS = {"default": ("side_pass", []), "seed": ("side_pass_seed", ["pipelines/seed.toml"])}


@pytest.fixture(scope="module", params=sorted(RUNS))
def report(request, tmp_path_factory) -> dict:
    """The eval report of one pipeline (default, or the seed's product) on the side-pass log."""
    name, presets = RUNS[request.param]
    given = os.environ.get("HFRECON_EVAL_RUNS")
    if given:
        report = json.loads((Path(given) / name / "side_pass.eval.json").read_text())
        report["pipeline"] = request.param
        return report
    out = tmp_path_factory.mktemp("seed_claims") / name
    files = [ROOT / "pipelines/default.toml", LOG.with_name("side_pass.target.toml")]
    cfg = load_config(files + [ROOT / p for p in presets])
    cfg.output.rerun = cfg.output.mcap = False
    cfg.output.every = 1_000_000  # only the final grids are scored
    reconstruct(LOG, cfg, out)
    assert run(["evaluate", str(out), "--no-plots"]) == 0
    report = json.loads((out / "side_pass.eval.json").read_text())
    report["pipeline"] = request.param
    return report


def _known_failure(request, report: dict, pipeline: str, why: str) -> None:
    """Mark a measured, explained failure as a strict xfail (a pass then fails the suite)."""
    if report["pipeline"] == pipeline:
        request.applymarker(pytest.mark.xfail(reason=why, strict=True))


def _get(report: dict, method: str, *path: str) -> float:
    node = report["methods"][method]
    assert "skipped" not in node, f"{method} was not scored: {node['skipped']}"
    for p in path:
        node = node[p]
    return node


def test_claim_1_fused_completes_the_unseen_side_better_than_hilbert(request, report):
    fused = _get(report, "fused", "surface", "unseen", "recall")
    hilbert = _get(report, "hilbert", "surface", "unseen", "recall")
    assert fused > hilbert, f"unseen recall: fused {fused:.3f} <= Hilbert-only {hilbert:.3f}"


def test_claim_2_fused_is_as_accurate_as_the_prior_on_the_seen_side(report):
    fused = _get(report, "fused", "surface", "seen", "precision")
    prior = _get(report, "prior", "surface", "seen", "precision")
    assert fused >= prior, f"seen precision: fused {fused:.3f} < prior-only {prior:.3f}"


def test_claim_3_fused_has_fewer_occluded_false_positives_than_hilbert(request, report):
    _known_failure(
        request, report, "default", "completing the never-seen side adds cells off the true band"
    )
    _known_failure(request, report, "seed", "the calibrated Hilbert-only grid has 0 here too")
    fused = _get(report, "fused", "occluded", "fp_cells")
    hilbert = _get(report, "hilbert", "occluded", "fp_cells")
    assert fused < hilbert, f"occluded false positives: fused {fused} >= Hilbert-only {hilbert}"
