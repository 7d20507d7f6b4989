#!/usr/bin/env bash
# Regenerate the sample-log pages of docs/evaluation/: the campaign pipelines/sample-logs-eval.toml
# (every sample log x fusion preset, evaluated; OctoMap on the default preset) run by `hfrecon
# batch`, then its reports, plots and campaign table copied into docs (not the grids: tens of MB).
#   scripts/evaluate_sample_logs.sh [DOCS_DIR]     (default docs/evaluation; ~15 min on 2 cores)
#   ONLY="side_pass-*" scripts/evaluate_sample_logs.sh      (a subset; see `hfrecon batch --only`)
#   RUNS=dir: where the campaign's run folders go (default work/sample-logs-eval, git-ignored;
#   a second call skips the runs that are finished there)
set -euo pipefail
cd "$(dirname "$0")/.."
export MPLBACKEND=Agg
docs=${1:-docs/evaluation}
runs=${RUNS:-work/sample-logs-eval}
only=(); if [ -n "${ONLY:-}" ]; then only=(--only "$ONLY"); fi
python3 -m hfrecon batch pipelines/sample-logs-eval.toml --out "$runs" "${only[@]}"
mkdir -p "$docs"
for run in "$runs"/*/; do
  name=$(basename "$run")
  compgen -G "$run*.eval.json" >/dev/null || continue  # a run without truth or a failed one
  mkdir -p "$docs/$name"
  cp "$run"/*.eval.json "$run"/*.eval.md "$run"/*.roc.png "$run"/*.fscore.png "$docs/$name/"
  # the slices (~0.3 MB each) only for the default and the seed's preset
  case "$name" in *-default | *-seed) cp "$run"/*.slices.png "$docs/$name/" ;; esac
done
cp "$runs/campaign.md" "$docs/sample-logs.md"
echo "wrote $docs/sample-logs.md and the run pages beside it"
