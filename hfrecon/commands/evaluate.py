"""`hfrecon evaluate`: score a run folder (or a folder of run folders) against ground truth."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from pathlib import Path

import typer

from hfrecon.commands._common import console

TABLE_WIDTH = 120  # the table fits this, or the terminal if narrower
# two-line terminal headers: no word over 6 letters, so 15 columns fit in 120
SHORT_HEADERS = {
    "ROC-AUC": "ROC\nAUC", "best F1": "best\nF1", "F-score": "F\nall", "F raw": "F\nraw",
    "F seen": "F\nseen",
    "F unseen": "F\nunseen", "recall seen": "recall\nseen", "recall unseen": "recall\nunseen",
    "precision seen": "prec.\nseen", "Chamfer seen m": "CD m\nseen",
    "Chamfer unseen m": "CD m\nunseen", "occluded FP": "occl.\nFP", "cell F": "cell\nF",
    "cell thr": "cell\nthr",
}  # fmt: skip


def _truth_for(run_dir: Path, truth: Path | None) -> Path | None:
    """An explicit truth file, a truth folder (several runs), or None for the default."""
    if truth is None or not truth.is_dir():
        return truth
    from hfrecon.evaluation import default_truth_path, load_run

    return truth / default_truth_path(load_run(run_dir)).name


def _print_table(results: list[tuple[str, dict]], several: bool) -> None:
    from rich import box
    from rich.console import Console
    from rich.table import Table

    from hfrecon import evaluation

    # a terminal's own width, at most TABLE_WIDTH; a pipe or file gets TABLE_WIDTH
    width = min(console.width, TABLE_WIDTH) if console.is_terminal else TABLE_WIDTH
    out = Console(width=width, file=console.file)
    for name, report in results:
        # one table per run, named in its title: the columns stay as narrow as one run's
        title = f"evaluation: {name}" if several else "evaluation"
        table = Table(title=title, title_justify="left", box=box.SIMPLE_HEAD, padding=0)
        table.add_column("method", style="bold cyan", no_wrap=True)
        for col, _ in evaluation.TABLE_COLUMNS:
            table.add_column(
                SHORT_HEADERS.get(col, col), justify="right", no_wrap=True, min_width=6
            )
        for row in evaluation.table_rows(report):
            table.add_row(*row)
        out.print(table)


@contextlib.contextmanager
def _progress(enabled: bool) -> Iterator:
    """A rich progress display for the long phases of `evaluate_run` (None when disabled)."""
    if not enabled:
        yield None
        return
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TaskID,
        TextColumn,
        TimeElapsedColumn,
    )

    labels = {"log": "reading the log", "octomap": "OctoMap baseline", "score": "scoring grids"}
    with Progress(
        TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
        console=console, transient=True,
    ) as bar:  # fmt: skip
        tasks: dict[str, TaskID] = {}

        def update(phase: str, done: int, total: int | None) -> None:
            if phase not in tasks:
                tasks[phase] = bar.add_task(labels.get(phase, phase), total=total)
            bar.update(tasks[phase], completed=done, total=total)

        yield update


def register(app: typer.Typer) -> None:
    """Add `evaluate` to the app."""

    @app.command()
    def evaluate(
        path: Path = typer.Argument(..., help="Run folder, or a folder of run folders."),
        truth: Path = typer.Option(
            None,
            "--truth",
            "-t",
            help="Ground truth (.truth.npz; a folder of them for several runs). "
            "Default: <log>.truth.npz beside the log named in summary.json.",
        ),
        octomap: bool = typer.Option(False, "--octomap", help="Also score the OctoMap baseline."),
        out: Path = typer.Option(None, "--out", "-o", help="Write reports here (default: run)."),
        threshold: float = typer.Option(
            None, "--threshold", help="F-score distance in m (default 3 cells)."
        ),
        level: float = typer.Option(
            None, "--level", help="Iso level of the surfaces (default: the run's meshing.level)."
        ),
        plots: bool = typer.Option(True, "--plots/--no-plots", help="Write the PNG plots."),
    ) -> None:
        """Score occupancy (ROC-AUC, F1), surface (Chamfer, F-score seen/unseen), cells and
        occluded false positives of every grid of a run, and of the hit-count baselines (plus
        OctoMap with --octomap), against the ground truth; write JSON, MD, PNG."""
        from hfrecon import evaluation
        from hfrecon.atomic import write_json, write_text
        from hfrecon.io.run_folder import run_folders

        runs = run_folders(path)
        several = len(runs) > 1
        results = []
        for run_dir in runs:
            with _progress(console.is_terminal) as progress:
                ev = evaluation.evaluate_run(
                    run_dir, _truth_for(run_dir, truth), octomap=octomap,
                    threshold_m=threshold, level=level, progress=progress,
                )  # fmt: skip
            target = (out / run_dir.name if several else out) if out else None
            written = evaluation.write_outputs(ev, target, plots=plots)
            results.append((run_dir.name, ev.report))  # folder names stay unique
            if not several:
                names = ", ".join(str(p) for p in written)
                console.print(f"wrote {names}", highlight=False, markup=False)
        _print_table(results, several)
        if several:
            dest = out or path
            dest.mkdir(parents=True, exist_ok=True)
            blocks = [f"## {name}\n\n{evaluation.markdown_table(r)}\n" for name, r in results]
            write_text(dest / "evaluation.md", "\n".join(blocks))
            write_json(dest / "evaluation.json", {name: r for name, r in results})
            console.print(
                f"wrote {dest / 'evaluation.md'}, {dest / 'evaluation.json'}", markup=False
            )
