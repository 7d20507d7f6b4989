"""The campaign summary: per run, and mean / worst per group, method and metric over the runs
that were evaluated; written as campaign.json and campaign.md in the campaign's folder."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

SUMMARY_FORMAT = "hfrecon-campaign/1"

# leaves of a method's report that are sizes, not scores: not averaged
_COUNTS = {
    "positives",
    "cells",
    "pred_points",
    "true_points",
    "mesh_faces",
    "occluded_free_cells",
    "best_f1_threshold",
}
# scores where lower is better (distances, false positives); every other score: higher is better
_LOWER = ("_m", "fp_cells", "fp_rate", "fp_volume_m3", "mean_p")

# the Markdown tables' columns: (header, dotted key in a method's report)
COLUMNS = (
    ("ROC-AUC", "occupancy.roc_auc"),
    ("F-score", "surface.fscore"),
    ("F seen", "surface.seen.fscore"),
    ("F unseen", "surface.unseen.fscore"),
    ("recall unseen", "surface.unseen.recall"),
    ("precision seen", "surface.seen.precision"),
    ("Chamfer m", "surface.chamfer_m"),
    ("occluded FP", "occluded.fp_cells"),
)


def lower_is_better(key: str) -> bool:
    """Whether a smaller value of this metric (dotted key) is the better one."""
    return key.rsplit(".", 1)[-1].endswith(_LOWER)


def _leaves(node: dict[str, Any], prefix: str = "") -> dict[str, float]:
    out: dict[str, float] = {}
    for key, value in node.items():
        dotted = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(_leaves(value, dotted + "."))
        elif isinstance(value, int | float) and not isinstance(value, bool):
            if key not in _COUNTS and math.isfinite(value):
                out[dotted] = float(value)
    return out


def _nest(flat: dict[str, float]) -> dict[str, Any]:
    root: dict[str, Any] = {}
    for dotted, value in flat.items():
        *parts, last = dotted.split(".")
        node = root
        for p in parts:
            node = node.setdefault(p, {})
        node[last] = value
    return root


def aggregate(groups: dict[str, list[dict[str, Any]]]) -> dict[str, Any]:
    """{group: {"n": runs, "mean": {method: nested}, "worst": {...}, "worst_run": {...}}} from
    each group's eval reports; a method's statistics are over the runs that scored it."""
    out: dict[str, Any] = {}
    for group, reports in groups.items():
        per: dict[str, dict[str, list[tuple[float, str]]]] = {}
        for report in reports:
            run = report["run"]["name"]
            for method, m in report.get("methods", {}).items():
                if "skipped" in m:
                    continue
                for key, value in _leaves(m).items():
                    per.setdefault(method, {}).setdefault(key, []).append((value, run))
        mean, worst, worst_run, count = {}, {}, {}, {}
        for method, metrics in per.items():
            flat_mean, flat_worst, flat_run = {}, {}, {}
            for key, values in metrics.items():
                flat_mean[key] = sum(v for v, _ in values) / len(values)
                pick = max if lower_is_better(key) else min
                flat_worst[key], flat_run[key] = pick(values, key=lambda vr: vr[0])
            mean[method], worst[method] = _nest(flat_mean), _nest(flat_worst)
            worst_run[method] = _nest(flat_run)
            count[method] = max(len(v) for v in metrics.values())
        out[group] = {
            "n": len(reports),
            "runs_per_method": count,
            "mean": mean,
            "worst": worst,
            "worst_run": worst_run,
        }
    return out


def _get(node: dict[str, Any] | None, dotted: str) -> Any:
    for part in dotted.split("."):
        if not isinstance(node, dict) or part not in node:
            return None
        node = node[part]
    return node


def _fmt(value: Any, key: str) -> str:
    if value is None:
        return "-"
    if key.endswith("fp_cells"):  # a count; its mean need not be whole
        return f"{value:.0f}" if float(value).is_integer() else f"{value:.1f}"
    return f"{value:.3f}"


def _label(method: str, reports: list[dict[str, Any]]) -> str:
    for r in reports:
        label = _get(r, f"methods.{method}.label")
        if label:
            return str(label)
    return method


def markdown(summary: dict[str, Any], reports: dict[str, dict[str, Any]]) -> str:
    """campaign.md: the status of every run, mean and worst per group and method, per run."""
    head = "| " + " | ".join(h for h, _ in COLUMNS) + " |"
    sep = "|---" * (len(COLUMNS) + 2) + "|"
    lines = [f"# Campaign `{Path(summary['campaign']).name}`", ""]
    c = summary["counts"]
    lines += [
        f"{c['runs']} runs: {c['done']} done, {c['skipped']} skipped (finished before), "
        f"{c['failed']} failed; {summary['wall_s']:.1f} s wall.",
        "",
    ]
    for group, agg in summary["aggregate"].items():
        for stat in ("mean", "worst"):
            lines += [f"## {group}: {stat} over {agg['n']} runs", ""]
            worst = stat == "worst"
            extra = " lowest F-score |" if worst else ""
            lines += ["| method | runs " + head + extra, sep + ("---|" if worst else "")]
            for method, values in agg[stat].items():
                cells = [_fmt(_get(values, key), key) for _, key in COLUMNS]
                if worst:  # which run it is
                    cells.append(str(_get(agg["worst_run"][method], "surface.fscore") or "-"))
                label = _label(method, list(reports.values()))
                n = agg["runs_per_method"][method]
                lines.append(f"| {label} | {n} | " + " | ".join(cells) + " |")
            lines.append("")
    lines += ["## Per run", "", "| run | method " + head, sep]
    for run in summary["runs"]:
        report = reports.get(run["name"])
        if report is None:
            what = run.get("error") or "not evaluated (no truth file)"
            lines.append(f"| {run['name']} | {run['status']}: {what} |" + " |" * len(COLUMNS))
            continue
        for method, m in report["methods"].items():
            if "skipped" in m:
                continue
            cells = [_fmt(_get(m, key), key) for _, key in COLUMNS]
            lines.append(
                f"| {run['name']} | {m.get('label', method)} | " + " | ".join(cells) + " |"
            )
    failed = [r for r in summary["runs"] if r["status"] == "failed"]
    if failed:
        lines += ["", "## Failed", ""] + [f"- {r['name']}: {r['error']}" for r in failed]
    return "\n".join(lines) + "\n"


def write_summary(campaign, results, out: Path, *, engine: dict[str, Any], wall_s: float):
    """Write campaign.json and campaign.md into `out`; returns (summary, json path, md path)."""
    from hfrecon.atomic import write_json, write_text

    reports: dict[str, dict[str, Any]] = {}
    runs, groups = [], {}
    before = _previous_runs(out / "campaign.json")
    for spec, r in zip(campaign.runs, results, strict=True):
        entry = {
            "name": spec.name,
            "group": spec.group,
            "log": str(spec.log),
            "truth": str(spec.truth) if spec.truth else None,
            "folder": spec.name,
            "status": r["status"],
        }
        # a skipped run keeps the timings of the campaign that did it
        timed = before.get(spec.name, {}) if r["status"] == "skipped" else r
        for key in ("wall_s", "cpu_s", "process_s", "evaluate_s", "pid"):
            if key in timed:
                entry[key] = timed[key]
        for key in ("error", "traceback"):
            if key in r:
                entry[key] = r[key]
        runs.append(entry)
        report = r.get("report")
        if report:
            report = dict(report, run=dict(report.get("run", {}), name=spec.name))
            reports[spec.name] = report
            groups.setdefault(spec.group, []).append(report)
    counts = {s: sum(r["status"] == s for r in runs) for s in ("done", "skipped", "failed")}
    summary = {
        "format": SUMMARY_FORMAT,
        "campaign": str(campaign.source),
        "settings": campaign.settings,
        "engine": engine,
        "wall_s": round(wall_s, 3),
        "counts": {"runs": len(runs), **counts},
        "failed": [r["name"] for r in runs if r["status"] == "failed"],
        "aggregate": aggregate(groups),
        "runs": runs,
    }
    json_path, md_path = out / "campaign.json", out / "campaign.md"
    write_json(json_path, summary)
    write_text(md_path, markdown(summary, reports))
    return summary, json_path, md_path


def _previous_runs(path: Path) -> dict[str, dict[str, Any]]:
    import json

    try:
        return {r["name"]: r for r in json.loads(path.read_text()).get("runs", [])}
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return {}


def floor_reports(summary: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """The campaign's mean and worst as eval-report-like dicts named `<group>.mean` and
    `<group>.worst`, for `hfrecon.evaluation.check_floors`."""
    out = {}
    for group, agg in summary["aggregate"].items():
        for stat in ("mean", "worst"):
            out[f"{group}.{stat}"] = {"methods": agg[stat]}
    return out


def check_campaign_floors(
    summary: dict[str, Any], reports: dict[str, dict[str, Any]], floors: dict[str, Any]
) -> list[tuple[str, Any, str, bool]]:
    """`hfrecon.evaluation.check_floors` rows for a floors table (tests/quality_floors.toml):
    its run tables against the runs' reports, and its `[campaign.<group>.mean|worst]` tables
    against the campaign's mean and worst. A floor whose run or value is missing fails."""
    from hfrecon.evaluation import check_floors

    runs = {k: v for k, v in floors.items() if k != "campaign"}
    rows = check_floors(reports, runs)
    flat = {
        f"{group}.{stat}": bounds
        for group, stats in floors.get("campaign", {}).items()
        for stat, bounds in stats.items()
    }
    rows += [
        (f"campaign.{key}", value, text, ok)
        for key, value, text, ok in check_floors(floor_reports(summary), flat)
    ]
    return rows
