"""`hfrecon evaluate`: score a run folder (or a folder of run folders) against ground truth."""

from __future__ import annotations

from pathlib import Path

import typer

from hfrecon.commands._common import console


def _run_dirs(path: Path) -> list[Path]:
    """`path` itself when it is a run folder, else its run sub-folders (sorted)."""
    from hfrecon.errors import InputError

    if not path.is_dir():
        raise InputError(f"{path}: not a folder (expected a run folder from `hfrecon process`)")
    if any(path.glob("*.fused.npz")):
        return [path]
    runs = sorted(p.parent for p in path.glob("*/*.fused.npz"))
    if not runs:
        raise InputError(f"{path}: no run folders (<stem>.fused.npz) here or one level below")
    return sorted(set(runs))


def _truth_for(run_dir: Path, truth: Path | None) -> Path | None:
    """An explicit truth file, a truth folder (several runs), or None for the default."""
    if truth is None or not truth.is_dir():
        return truth
    from hfrecon import evaluation

    default = evaluation.default_truth_path(evaluation.load_run(run_dir))
    return truth / default.name


def _print_table(results: list[tuple[str, dict]], several: bool) -> None:
    from rich.table import Table

    from hfrecon import evaluation

    table = Table(title="evaluation", title_justify="left")
    if several:
        table.add_column("run", style="bold")
    table.add_column("method", style="bold cyan")
    for col, _ in evaluation.TABLE_COLUMNS:
        table.add_column(col, justify="right")
    for name, report in results:
        for row in evaluation.table_rows(report):
            table.add_row(*([name] if several else []), *row)
    # wide on purpose: a narrow terminal wraps lines rather than truncating numbers
    from rich.console import Console

    Console(width=max(console.width, 190)).print(table)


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
        """Score occupancy (ROC-AUC, F1), surface (Chamfer, F-score seen/unseen) and occluded
        false positives of every grid of a run against the ground truth; write JSON, MD, PNG."""
        import json

        from hfrecon import evaluation

        runs = _run_dirs(path)
        several = len(runs) > 1
        results = []
        for run_dir in runs:
            ev = evaluation.evaluate_run(
                run_dir, _truth_for(run_dir, truth), octomap=octomap,
                threshold_m=threshold, level=level,
            )  # fmt: skip
            target = (out / run_dir.name if several else out) if out else None
            written = evaluation.write_outputs(ev, target, plots=plots)
            results.append((run_dir.name, ev.report))  # folder names stay unique
            if not several:
                console.print(f"wrote {', '.join(str(p) for p in written)}", highlight=False)
        _print_table(results, several)
        if several:
            dest = out or path
            dest.mkdir(parents=True, exist_ok=True)
            blocks = [f"## {name}\n\n{evaluation.markdown_table(r)}\n" for name, r in results]
            evaluation.atomic_write_bytes(dest / "evaluation.md", "\n".join(blocks).encode())
            combined = {name: r for name, r in results}
            evaluation.atomic_write_bytes(
                dest / "evaluation.json", (json.dumps(combined, indent=2) + "\n").encode()
            )
            console.print(f"wrote {dest / 'evaluation.md'}, {dest / 'evaluation.json'}")
