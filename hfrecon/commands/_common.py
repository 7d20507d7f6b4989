"""What every command shares: consoles, the pipeline/--set options, and the results table."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import typer
from rich.console import Console
from rich.table import Table
from rich.text import Text

console = Console()
err_console = Console(stderr=True)

PipelineOpt = typer.Option(
    None,
    "--pipeline",
    "-p",
    metavar="FILE",
    help="Pipeline TOML file applied over the defaults (repeatable: applied in order).",
)
SetOpt = typer.Option(
    None,
    "--set",
    "-s",
    metavar="KEY=VALUE",
    help="Override one value, e.g. hilbert.neighbours=8 (repeatable).",
)


def resolve_config(pipeline: list[Path] | None, overrides: list[str] | None):
    """Defaults + pipeline files + --set overrides -> PipelineConfig."""
    from hfrecon.config import load_config

    return load_config(list(pipeline or []), list(overrides or []))


def results_table(title: str, rows: Sequence[tuple[str, str | Text]]) -> Table:
    """The one two-column results table every command prints at its end; values are literal text
    (paths and warnings may hold brackets that rich would read as markup), styled only as `Text`."""
    table = Table(title=Text(title), show_header=False, title_justify="left")
    table.add_column(style="bold cyan")
    table.add_column()
    for key, value in rows:
        table.add_row(Text(key), value if isinstance(value, Text) else Text(value))
    return table


# Input-source options shared by the commands that read a log (`info`, `process`).
PointsTopicOpt = typer.Option(
    None, "--points-topic", help="Point-cloud topic (when the log has several)."
)
PoseTopicOpt = typer.Option(
    None, "--pose-topic", help="PoseStamped/Odometry/PoseInFrame topic instead of /tf."
)
FixedFrameOpt = typer.Option(
    None, "--fixed-frame", help="World frame of the TF tree (default: its root)."
)
