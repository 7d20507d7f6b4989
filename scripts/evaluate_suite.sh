#!/usr/bin/env bash
# The development suite end to end: make its dives (scripts/make_suite.py; FlightGear meshes, see
# its --help), run the campaign pipelines/suite-dev.toml with `hfrecon batch`, and copy the
# campaign table to docs/evaluation/suite-dev.md. ~15-20 min on 2 quiet cores.
#   scripts/evaluate_suite.sh FG_ROOT [RUNS_DIR]     (RUNS_DIR default work/suite-dev-runs;
#   the counts preset goes to RUNS_DIR-counts)
#   WORKERS=n: Ray workers (default: the core count)
set -euo pipefail
cd "$(dirname "$0")/.."
export MPLBACKEND=Agg
fg=${1:?usage: scripts/evaluate_suite.sh FG_ROOT [RUNS_DIR] (FG_ROOT: see scripts/make_suite.py --help)}
runs=${2:-work/suite-dev-runs}
python3 scripts/make_suite.py --fg-root "$fg"
workers=(); if [ -n "${WORKERS:-}" ]; then workers=(--workers "$WORKERS"); fi
python3 -m hfrecon batch pipelines/suite-dev.toml --out "$runs" "${workers[@]}"
cp "$runs/campaign.md" docs/evaluation/suite-dev.md
# the counts preset (issue 16) on the same dives; its OctoMap rows would repeat the default's
python3 -m hfrecon batch pipelines/suite-dev.toml --pipeline pipelines/counts.toml --no-octomap \
  --out "$runs-counts" "${workers[@]}"
cp "$runs-counts/campaign.md" docs/evaluation/suite-dev-counts.md
echo "wrote docs/evaluation/suite-dev.md and suite-dev-counts.md"
