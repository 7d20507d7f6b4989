"""`hfrecon batch CAMPAIGN`: process and evaluate every log of a campaign as Ray tasks."""

from __future__ import annotations

from pathlib import Path

import typer

from hfrecon.commands._common import PipelineOpt, SetOpt, console, err_console


def register(app: typer.Typer) -> None:
    """Add `batch` to the app."""

    @app.command("batch")
    def batch(
        campaign: Path = typer.Argument(
            ..., help="Campaign file (.toml) or a folder of logs (*.mcap)."
        ),
        out: Path = typer.Option(
            ..., "--out", "-o", help="Campaign folder: one run folder per run + campaign.json/md."
        ),
        pipeline: list[Path] = PipelineOpt,
        set_: list[str] = SetOpt,
        workers: int | None = typer.Option(
            None, "--workers", "-j", min=1, help="Local Ray workers (default: the core count)."
        ),
        address: str | None = typer.Option(
            None, "--address", help="Existing Ray cluster to run on (e.g. ray://host:10001)."
        ),
        logs: Path | None = typer.Option(
            None, "--logs", help="Folder the campaign file's logs are in (overrides its `logs`)."
        ),
        octomap: bool | None = typer.Option(
            None, "--octomap/--no-octomap", help="Score the OctoMap baseline (default: campaign)."
        ),
        plots: bool | None = typer.Option(
            None, "--plots/--no-plots", help="Write the evaluation plots (default: campaign)."
        ),
        floors: Path | None = typer.Option(
            None, "--floors", help="Fail when a run or the campaign's mean/worst is below these."
        ),
        only: str | None = typer.Option(
            None, "--only", help="Only these runs (comma-separated names or shell patterns)."
        ),
        force: bool = typer.Option(False, "--force", help="Redo finished runs too."),
        serial: bool = typer.Option(
            False, "--serial", help="One after another in this process, without Ray."
        ),
    ) -> None:
        """Process every log of CAMPAIGN (and evaluate it when `<stem>.truth.npz` is there), one
        Ray task per run; finished runs are skipped. Writes one run folder per run into OUT, and
        OUT/campaign.json, OUT/campaign.md (per run; mean and worst per method and metric).
        Exits 1 when a run failed (the others still finish) or a floor is not met."""
        from hfrecon.batch import load_campaign, run_campaign
        from hfrecon.batch.campaign import select

        spec = load_campaign(
            campaign,
            pipelines=list(pipeline or []),
            overrides=list(set_ or []),
            logs_root=logs,
            octomap=octomap,
            plots=plots,
        )
        if only:
            spec = select(spec, [p.strip() for p in only.split(",") if p.strip()])
        with _Progress() as progress:
            result = run_campaign(
                spec,
                out,
                workers=workers,
                address=address,
                force=force,
                serial=serial,
                on_start=progress.start,
                on_result=progress.done,
            )
        c = result.summary["counts"]
        console.print(
            f"campaign: {c['runs']} runs, {c['done']} done, {c['skipped']} skipped, "
            f"{c['failed']} failed in {result.wall_s:.1f} s; wrote {result.json_path}, "
            f"{result.md_path}",
            highlight=False,
        )
        code = 0
        if floors is not None:
            code = _check_floors(result, floors)
        for r in result.failed:
            err_console.print(f"[bold red]failed:[/] {r['name']}: {r['error']}", highlight=False)
        if result.failed:
            names = ", ".join(r["name"] for r in result.failed)
            err_console.print(f"[bold red]{len(result.failed)} run(s) failed:[/] {names}")
            code = 1
        if code:
            raise typer.Exit(code)


def _check_floors(result, floors: Path) -> int:
    from hfrecon.batch.summary import check_campaign_floors
    from hfrecon.config import read_toml

    reports = {r["name"]: r["report"] for r in result.results if r.get("report")}
    rows = check_campaign_floors(result.summary, reports, read_toml(floors))
    width = max((len(r[0]) for r in rows), default=10)
    for key, value, bound, ok in rows:
        shown = "missing" if value is None else f"{value:.4f}"
        mark = "ok  " if ok else "[bold red]FAIL[/]"
        console.print(f"{mark} {key:<{width}} {shown:>10} {bound}", highlight=False)
    failed = sum(not r[3] for r in rows)
    console.print(f"floors: {len(rows) - failed} passed, {failed} failed")
    return 1 if failed or not rows else 0


class _Progress:
    """A rich bar over the campaign's runs: finished / total, failures, the last one done."""

    def __enter__(self):
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            TextColumn,
            TimeElapsedColumn,
        )

        self.progress = Progress(
            TextColumn("[bold]batch"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("{task.fields[failed]} failed"),
            TimeElapsedColumn(),
            TextColumn("{task.fields[last]}"),
            console=console,
        )
        self.progress.__enter__()
        self.task = self.progress.add_task("runs", total=None, failed=0, last="")
        self.failed = 0
        return self

    def start(self, total: int, todo: int) -> None:
        self.progress.update(self.task, total=total, last=f"{todo} to run")

    def done(self, result: dict) -> None:
        if result["status"] == "failed":
            self.failed += 1
        wall = f" {result['wall_s']:.0f} s" if "wall_s" in result else ""
        self.progress.update(
            self.task,
            advance=1,
            failed=self.failed,
            last=f"{result['name']}: {result['status']}{wall}",
        )

    def __exit__(self, *exc) -> None:
        self.progress.__exit__(*exc)
