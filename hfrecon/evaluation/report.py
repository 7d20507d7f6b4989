"""The evaluation report as text: the dotted look-up, the method table (Markdown and rows for
the terminal), the Markdown file, and writing the report files of a run."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

from hfrecon.atomic import write_json, write_text
from hfrecon.io.run_folder import RunPaths

if TYPE_CHECKING:
    from hfrecon.evaluation.scoring import Evaluation

TABLE_COLUMNS = (
    ("ROC-AUC", ("occupancy", "roc_auc")),
    ("best F1", ("occupancy", "best_f1")),
    ("F-score", ("surface", "fscore")),
    ("F raw", ("surface_raw", "fscore")),
    ("F seen", ("surface", "seen", "fscore")),
    ("F unseen", ("surface", "unseen", "fscore")),
    ("recall seen", ("surface", "seen", "recall")),
    ("recall unseen", ("surface", "unseen", "recall")),
    ("precision seen", ("surface", "seen", "precision")),
    ("Chamfer seen m", ("surface", "seen", "chamfer_m")),
    ("Chamfer unseen m", ("surface", "unseen", "chamfer_m")),
    ("occluded FP", ("occluded", "fp_cells")),
    ("cell F", ("cell", "fscore")),
    ("cell thr", ("cell", "threshold")),
)


def lookup(report: dict[str, Any], dotted: str) -> Any:
    """`report` value at a dotted path such as 'methods.fused.surface.fscore' (None if absent)."""
    node: Any = report
    for part in dotted.split("."):
        if not isinstance(node, dict) or part not in node:
            return None
        node = node[part]
    return node


def _fmt(value: Any) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.3f}"
    return str(value)


def table_rows(report: dict[str, Any]) -> list[list[str]]:
    """One row per scored method: label then the TABLE_COLUMNS values as text."""
    rows = []
    for m in report["methods"].values():
        if "skipped" in m:
            continue
        rows.append([m["label"]] + [_fmt(lookup(m, ".".join(p))) for _, p in TABLE_COLUMNS])
    return rows


def markdown_table(report: dict[str, Any], first: str = "method", prefix: list[str] | None = None):
    """The report's table as Markdown (`prefix` cells go before each row, e.g. the run name)."""
    head = [first] + [c for c, _ in TABLE_COLUMNS]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for row in table_rows(report):
        lines.append("| " + " | ".join((prefix or []) + row) + " |")
    return "\n".join(lines)


def report_markdown(report: dict[str, Any]) -> str:
    """The Markdown file written beside the JSON: settings, then the table."""
    s, c = report["settings"], report["counts"]
    lines = [
        f"# Evaluation of `{report['run']['stem']}`",
        "",
        f"F-score threshold {s['threshold_m']:.3f} m; surface band +-{s['band_m']:.3f} m; "
        f"iso level {s['level']} (0.5 = unknown is never occupied); observed cells from "
        f"{s['observed_from']}; {c['occluded_cells']} of {c['target_cells']} target cells "
        f"occluded; {c['seen_points']} of {c['surface_points']} true surface samples seen.",
        "",
        markdown_table(report),
        "",
    ]
    skipped = [f"{k}: {v['skipped']}" for k, v in report["methods"].items() if "skipped" in v]
    if skipped:
        lines += ["Not scored: " + "; ".join(skipped), ""]
    return "\n".join(lines)


def write_outputs(ev: Evaluation, out_dir: Path | None = None, plots: bool = True) -> list[Path]:
    """Write `<stem>.eval.json`, `<stem>.eval.md` and the PNG plots; returns the paths."""
    out_dir = Path(out_dir or ev.run.run_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    where = RunPaths(out_dir, ev.run.stem)
    paths = [where.eval_file("eval.json"), where.eval_file("eval.md")]
    write_json(paths[0], ev.report)
    write_text(paths[1], report_markdown(ev.report))
    if plots:
        import hfrecon.evaluation.plots as _plots

        paths += _plots.write_plots(ev, where)
    return paths
