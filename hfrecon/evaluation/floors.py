"""Quality floors (the CI gates): eval reports against a floors table."""

from __future__ import annotations

from typing import Any

from hfrecon.evaluation.report import _fmt, lookup


def check_floors(
    reports: dict[str, dict[str, Any]], floors: dict[str, Any]
) -> list[tuple[str, Any, str, bool]]:
    """Compare reports (run name -> eval report) with a floors table.

    `floors` is `{run: {"min": {"method.dotted.key": floor}, "max": {...: ceiling},
    "above": {"method.key": "other_method.key"}}}` (the layout of `tests/quality_floors.toml`;
    other keys of a run, such as its log and pipelines, are ignored here); returns
    (run.key, measured, bound text, passed) rows. A run or value that is missing fails: a gate
    that cannot be measured must not pass."""
    rows = []
    for run, bounds in floors.items():
        report = reports.get(run)

        def get(key: str, report=report) -> Any:
            return lookup(report, f"methods.{key}") if report else None

        for kind, sign in (("min", ">="), ("max", "<=")):
            for key, bound in bounds.get(kind, {}).items():
                value = get(key)
                ok = value is not None and (value >= bound if kind == "min" else value <= bound)
                rows.append((f"{run}.{key}", value, f"{sign} {bound}", bool(ok)))
        for key, other in bounds.get("above", {}).items():
            value, ref = get(key), get(other)
            ok = value is not None and ref is not None and value > ref
            rows.append((f"{run}.{key}", value, f"> {other} ({_fmt(ref)})", bool(ok)))
    return rows
