#!/usr/bin/env bash
# Regenerate docs/evaluation/: every sample log processed with each fusion preset and scored by
# `hfrecon evaluate` (JSON, Markdown tables, PNG plots). One command:
#   scripts/evaluate_sample_logs.sh [OUT_DIR]      (default docs/evaluation; ~15 min on 2 cores)
#   LOGS="side_pass" PRESETS="default mirror" scripts/evaluate_sample_logs.sh
# The default preset's run also scores the OctoMap baseline. Presets: default = all three experts
# (poe_x_prior), seed = Hilbert x prior (the seed's product), prior-poe = Hilbert + prior (normalised
# product of experts), mirror = Hilbert + mirror, mirror-prior = all three by plain poe.
set -euo pipefail
cd "$(dirname "$0")/.."
export MPLBACKEND=Agg
out=${1:-docs/evaluation}
logs=${LOGS:-side_pass orbit tiny}
presets=${PRESETS:-default seed prior-poe mirror mirror-prior}
mkdir -p "$out"
for log in $logs; do
  for preset in $presets; do
    run="$out/$log-$preset"
    args=(--pipeline pipelines/default.toml --pipeline "sample_logs/$log.target.toml")
    # default.toml restates every default, the target too: it must not come after the target
    if [ "$preset" != default ]; then args+=(--pipeline "pipelines/$preset.toml"); fi
    python3 -m hfrecon process "sample_logs/$log.mcap" "${args[@]}" \
      --no-rerun --no-mcap --every 1000000 --out "$run" --force >/dev/null
    # the OctoMap baseline once per log (it does not depend on the preset)
    octo=(); if [ "$preset" = default ]; then octo=(--octomap); fi
    python3 -m hfrecon evaluate "$run" "${octo[@]}" >/dev/null
    # keep the reports and plots, not the grids (tens of MB) nor machine-specific summaries;
    # the slices only for the default and the seed preset (~0.3 MB each)
    rm -f "$run"/*.fused.npz "$run"/*.fused.ply "$run"/*.summary.json "$run"/*.config.toml
    case "$preset" in default | seed) ;; *) rm -f "$run"/*.slices.png ;; esac
    echo "evaluated $log with $preset"
  done
done
python3 - "$out" <<'PY'
import json, sys
from pathlib import Path
from hfrecon.evaluation import markdown_table
out = Path(sys.argv[1])
lines = ["# Evaluation of the sample logs", "",
         "Regenerate: `scripts/evaluate_sample_logs.sh`. One block per log and preset; the",
         "Hilbert-only row is the same map in every preset of a log.", ""]
reports = sorted(out.glob("*/*.eval.json"))
lines += ["| run | fused F | F seen | F unseen | recall seen | recall unseen | ROC-AUC | "
          "occluded FP |", "|---|---|---|---|---|---|---|---|"]
for path in reports:
    m = json.loads(path.read_text())["methods"]["fused"]
    s = m["surface"]
    cells = [s["fscore"], s["seen"]["fscore"], s["unseen"]["fscore"], s["seen"]["recall"],
             s["unseen"]["recall"], m["occupancy"]["roc_auc"]]
    lines.append(f"| {path.parent.name} | " + " | ".join(f"{v:.3f}" for v in cells)
                 + f" | {m['occluded']['fp_cells']} |")
lines.append("")
for path in reports:
    report = json.loads(path.read_text())
    s = report["settings"]
    lines += [f"## {path.parent.name}", "",
              f"F-score at {s['threshold_m']:.2f} m; observed cells from {s['observed_from']}.",
              "", markdown_table(report), "",
              f"![ROC]({path.parent.name}/{path.name[:-len('.eval.json')]}.roc.png) "
              f"![F-score]({path.parent.name}/{path.name[:-len('.eval.json')]}.fscore.png)", ""]
    slices = path.with_name(path.name[: -len(".eval.json")] + ".slices.png")
    if slices.exists():
        lines += [f"![slices]({path.parent.name}/{slices.name})", ""]
(out / "README.md").write_text("\n".join(lines))
print(f"wrote {out / 'README.md'}")
PY
