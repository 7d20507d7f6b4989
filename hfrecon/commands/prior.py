"""`hfrecon prior train` (train the shape prior from a recipe) and `hfrecon prior complete`
(complete a partial cloud with the prior and draw partial / completion / truth). The work is in
`hfrecon.prior.train.train_and_export` and `hfrecon.prior.complete_cloud.complete_cloud`."""

from __future__ import annotations

from pathlib import Path

import typer

from hfrecon.commands._common import console, results_table

prior_app = typer.Typer(help="Train the shape prior or look at what it completes.")


@prior_app.command("train")
def train_cmd(
    pipeline: Path = typer.Option(
        Path("pipelines/prior-aircraft.toml"), "--pipeline", "-p", help="Training recipe TOML."
    ),
    data_root: Path | None = typer.Option(
        None,
        "--data-root",
        help="Where flightgear-data-ai was unpacked (dpkg -x ... DIR) or installed (/); "
        "overrides data.root.",
    ),
    resume: bool = typer.Option(False, "--resume", help="Continue from the run's checkpoint."),
    steps: int | None = typer.Option(None, "--steps", help="Override train.steps."),
    stop_after: int | None = typer.Option(
        None, "--stop-after", help="Stop after this many steps of this call (resume later)."
    ),
    out: Path | None = typer.Option(None, "--out", help="Weights file (default: the recipe's)."),
) -> None:
    """Train (or resume) the flow-matching shape prior and export its weights."""
    import time

    import torch
    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

    from hfrecon.prior.recipe import data_paths, load_recipe
    from hfrecon.prior.train import train_and_export

    torch.set_num_threads(1)
    overrides: dict = {}
    if steps:
        overrides["train"] = {"steps": steps}
    if data_root is not None:
        overrides["data"] = {"root": str(data_root)}
    recipe = load_recipe(pipeline, overrides)
    paths = data_paths(recipe.data)  # a missing mesh is reported before anything starts
    t0 = time.time()
    columns = [
        TextColumn("{task.description}"),
        BarColumn(),
        TextColumn("{task.completed}/{task.total}"),
        TextColumn("loss {task.fields[loss]:.4f}"),
        TimeRemainingColumn(),
    ]
    with Progress(*columns, console=console) as bar:
        task = bar.add_task("sampling the dataset", total=recipe.train.steps, loss=float("nan"))
        result = train_and_export(
            recipe,
            paths=paths,
            weights=out,
            resume=resume,
            stop_after=stop_after,
            on_stage=lambda text: bar.update(task, description=text),
            progress=lambda s, n, loss: bar.update(task, completed=s, loss=loss),
            log=bar.console.print,
        )
    rows = [
        ("steps", str(result.steps)),
        ("final loss", f"{result.final_loss:.4f}"),
        ("weights", str(result.weights)),
        ("loss curve", str(result.loss_curve)),
        ("wall time", f"{time.time() - t0:.0f} s"),
    ]
    console.print(results_table("prior train", rows))


@prior_app.command("complete")
def complete_cmd(
    cloud: Path = typer.Argument(..., help="Partial cloud (.ply/.npy), target frame, metres."),
    weights: str = typer.Option("default", "--weights", "-w", help="Weights file or 'default'."),
    out: Path | None = typer.Option(None, "--out", "-o", help="Completed cloud (.ply/.npy)."),
    truth: Path | None = typer.Option(
        None, "--truth", help="True cloud (.ply/.npy, same frame) or a simulate X.truth.npz."
    ),
    length: float | None = typer.Option(
        None, "--length", help="Target length in metres (default: x extent of truth or cloud)."
    ),
    n: int = typer.Option(8192, "-n", "--samples", min=1, help="Completion samples."),
    temperature: float = typer.Option(
        0.8, "--temperature", min=1e-6, help="Sample std (0.8 measured sharper than 1)."
    ),
    seed: int = typer.Option(0, "--seed", help="Seed of the samples."),
) -> None:
    """Complete a partial cloud with the shape prior; writes the cloud and a PNG.

    CLOUD is in the target frame (x forward, y left, z up, origin at the target box centre),
    unless --truth is a simulate `X.truth.npz`: then CLOUD is in the world frame and the truth's
    T_world_target and target size place it."""
    import time

    from hfrecon.config import PriorConfig
    from hfrecon.prior.complete_cloud import complete_cloud

    decoding = PriorConfig()  # the solver tolerance `process` decodes at
    t0 = time.time()
    with console.status("prior complete") as status:
        result = complete_cloud(
            cloud,
            weights=weights,
            out=out,
            truth=truth,
            length=length,
            n=n,
            temperature=temperature,
            seed=seed,
            atol=decoding.atol,
            rtol=decoding.rtol,
            chunk=decoding.chunk,
            on_stage=lambda text: status.update(f"prior complete: {text}"),
        )
    rows = [
        ("input points", str(result.input_points)),
        ("length", f"{result.length:.3f} m"),
        ("completion", str(result.cloud)),
        ("figure", str(result.figure)),
        *((k, f"{v:.4f}") for k, v in result.scores.items()),
        ("wall time", f"{time.time() - t0:.0f} s"),
    ]
    console.print(results_table("prior complete", rows))


def register(app: typer.Typer) -> None:
    """Add this module's command(s) to the app."""
    app.add_typer(prior_app, name="prior")
