"""`hfrecon prior train` (train the shape prior from a recipe) and `hfrecon prior complete`
(complete a partial cloud with the prior and draw partial / completion / truth)."""

from __future__ import annotations

from pathlib import Path

import typer

from hfrecon.commands._common import console, results_table

prior_app = typer.Typer(help="Train the shape prior or look at what it completes.")


def _data_paths(data):
    from hfrecon.prior.dataset import flightgear_split, folder_split

    if data.mesh_folder:
        return folder_split(data.mesh_folder)
    return flightgear_split(data.split, data.root)


@prior_app.command("train")
def train_cmd(
    pipeline: Path = typer.Option(
        Path("pipelines/prior-aircraft.toml"), "--pipeline", "-p", help="Training recipe TOML."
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

    from hfrecon.prior.dataset import Normalisation, build_dataset
    from hfrecon.prior.train import export_weights, load_recipe, plot_losses, train

    torch.set_num_threads(1)
    recipe = load_recipe(pipeline, {"train": {"steps": steps}} if steps else None)
    spec, dspec = recipe.train, recipe.data
    t0 = time.time()
    with console.status("sampling the dataset (cached after the first run)"):
        sets = build_dataset(
            _data_paths(dspec),
            dspec.cache_dir,
            n_points=dspec.points_per_shape,
            n_views=dspec.views_per_shape,
            seed=dspec.seed,
        )
    norm = Normalisation.fit(sets["train"].points)
    columns = [
        TextColumn("training"),
        BarColumn(),
        TextColumn("{task.completed}/{task.total}"),
        TextColumn("loss {task.fields[loss]:.4f}"),
        TimeRemainingColumn(),
    ]
    with Progress(*columns, console=console) as bar:
        task = bar.add_task("train", total=spec.steps, loss=float("nan"))
        model, losses = train(
            recipe,
            sets["train"],
            norm,
            resume=resume,
            progress=lambda s, n, loss: bar.update(task, completed=s, loss=loss),
            log=bar.console.print,
            stop_after=stop_after,
            val=sets.get("val"),
        )
    out_dir = Path(spec.out_dir)
    plot_losses(losses, out_dir / "loss.png")
    weights = out or Path(spec.weights_out)
    card = {
        "objective": "conditional flow matching (rectified flow), velocity target (eps - x0) / T",
        "steps": len(losses),
        "train_shapes": len(sets["train"]),
        "val_shapes": len(sets["val"]) if "val" in sets else 0,
        "encoder_input": "partial view + mirror (y -> -y)" if spec.mirror_input else "partial",
        "encoder_points": spec.encoder_points,
        "recipe": recipe.model_dump(),
    }
    export_weights(model, norm, card, weights)
    console.print(
        results_table(
            "prior train",
            [
                ("steps", str(len(losses))),
                ("final loss", f"{sum(losses[-50:]) / max(1, len(losses[-50:])):.4f}"),
                ("weights", str(weights)),
                ("loss curve", str(out_dir / "loss.png")),
                ("wall time", f"{time.time() - t0:.0f} s"),
            ],
        )
    )


def _read_cloud(path: Path):
    """(N, 3) float64 points of a .npy or .ply file (InputError otherwise)."""
    import numpy as np

    from hfrecon.errors import InputError

    if not path.is_file():
        raise InputError(f"{path}: no such point-cloud file")
    if path.suffix.lower() == ".npy":
        pts = np.load(path)
    elif path.suffix.lower() == ".ply":
        import open3d as o3d

        pts = np.asarray(o3d.io.read_point_cloud(str(path)).points)
    else:
        raise InputError(f"{path}: point clouds are read from .npy or .ply files")
    pts = np.asarray(pts, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) == 0:
        raise InputError(f"{path}: expected an (N, 3) array of points, got shape {pts.shape}")
    pts = pts[np.isfinite(pts).all(1)]
    if len(pts) == 0:
        raise InputError(f"{path}: no finite points")
    return pts


def _write_cloud(path: Path, pts) -> None:
    """Write (N, 3) points to .npy or .ply atomically."""
    import os

    import numpy as np

    from hfrecon.errors import OutputError

    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.stem + ".tmp" + path.suffix)
    if path.suffix.lower() == ".npy":
        np.save(tmp, pts)
    elif path.suffix.lower() == ".ply":
        import open3d as o3d

        pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
        if not o3d.io.write_point_cloud(str(tmp), pcd):
            raise OutputError(f"{path}: cannot write the point cloud")
    else:
        raise OutputError(f"{path}: write the completion as .npy or .ply")
    os.replace(tmp, path)


def _plot_completion(path: Path, panels: list[tuple[str, object]]) -> None:
    """PNG: a top (x-y) and a side (x-z) projection of each (title, points) panel."""
    import os

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, len(panels), figsize=(4 * len(panels), 6), squeeze=False)
    for j, (title, pts) in enumerate(panels):
        for i, (a, b, name) in enumerate([(0, 1, "top (x-y)"), (0, 2, "side (x-z)")]):
            ax = axes[i, j]
            ax.scatter(pts[:, a], pts[:, b], s=0.3, c=pts[:, 3 - a - b], cmap="viridis")
            ax.set_aspect("equal")
            ax.set_title(f"{title}: {name}" if i == 0 else name, fontsize=9)
            ax.tick_params(labelsize=7)
    fig.tight_layout()
    tmp = path.with_name(path.stem + ".tmp.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    os.replace(tmp, path)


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
    import numpy as np

    from hfrecon.errors import InputError
    from hfrecon.geometry import invert, transform_points
    from hfrecon.prior.train import complete_unit, load_weights

    path = Path(__file__).resolve().parents[1] / "prior/weights/aircraft.pt"
    model, norm, blob = load_weights(path if weights == "default" else Path(weights))
    pts = _read_cloud(cloud)
    T_world_target, truth_pts = None, None
    if truth is not None and truth.suffix == ".npz":
        from hfrecon.truth import Truth

        t = Truth.load(truth)  # a missing or malformed file is a one-line InputError
        T_world_target = t.T_world_target
        truth_pts = transform_points(invert(T_world_target), t.surface_points)
        pts = transform_points(invert(T_world_target), pts)
        length = length or float(t.target_size[0])
    elif truth is not None:
        truth_pts = _read_cloud(truth)
    if length is None:
        ref = truth_pts if truth_pts is not None else pts
        length = float(np.ptp(ref[:, 0]))
    if not length > 0:
        raise InputError("cannot tell the target length: pass --length")
    card = blob.get("card", {})
    mirror = "mirror" in str(card.get("encoder_input", ""))
    done = length * complete_unit(
        model,
        norm,
        pts / length,
        n,
        encoder_points=int(card.get("encoder_points", 512)),
        mirror=mirror,
        temperature=temperature,
        seed=seed,
    )
    out = out or cloud.with_name(cloud.stem + ".completed.npy")
    written = done if T_world_target is None else transform_points(T_world_target, done)
    _write_cloud(out, written)
    png = out.with_suffix(".png")
    panels = [("partial input", pts), ("completion", done)]
    if truth_pts is not None:
        panels.append(("truth", truth_pts))
    _plot_completion(png, panels)
    rows = [
        ("input points", str(len(pts))),
        ("length", f"{length:.3f} m"),
        ("completion", str(out)),
        ("figure", str(png)),
    ]
    if truth_pts is not None:
        from hfrecon.prior.metrics import completion_scores

        sc = completion_scores(done, truth_pts)
        rows += [(k, f"{v:.4f}") for k, v in sc.items()]
    console.print(results_table("prior complete", rows))


def register(app: typer.Typer) -> None:
    """Add this module's command(s) to the app."""
    app.add_typer(prior_app, name="prior")
