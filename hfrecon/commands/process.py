"""`hfrecon process LOG`: reconstruct the target of a survey log into a new run folder."""

from __future__ import annotations

from pathlib import Path

import typer

from hfrecon.commands._common import (
    FixedFrameOpt,
    PipelineOpt,
    PointsTopicOpt,
    PoseTopicOpt,
    SetOpt,
    console,
    resolve_config,
    results_table,
)


def register(app: typer.Typer) -> None:
    """Add `process` to the app."""

    @app.command("process")
    def process(
        log: Path = typer.Argument(..., help="Survey log (MCAP) to reconstruct."),
        out: Path | None = typer.Option(
            None, "--out", "-o", help="Run folder (default: a new runs/<stem>-<time> folder)."
        ),
        pipeline: list[Path] = PipelineOpt,
        set_: list[str] = SetOpt,
        max_frames: int | None = typer.Option(
            None, "--max-frames", min=1, help="Stop after this many frames."
        ),
        every: int | None = typer.Option(
            None, "--every", min=1, help="Write grids and meshes every N frames."
        ),
        points_topic: str | None = PointsTopicOpt,
        pose_topic: str | None = PoseTopicOpt,
        fixed_frame: str | None = FixedFrameOpt,
        no_rerun: bool = typer.Option(False, "--no-rerun", help="Do not write the .rrd."),
        no_mcap: bool = typer.Option(False, "--no-mcap", help="Do not write the .mcap."),
        force: bool = typer.Option(False, "--force", help="Allow a non-empty --out folder."),
    ) -> None:
        """Run the Hilbert map and the shape prior frame by frame, fuse them and write the
        recording (.rrd), the Foxglove MCAP, the fused grids (.npz), the mesh (.ply) and a
        summary into one run folder."""
        cfg = resolve_config(pipeline, set_)
        _apply_flags(
            cfg, max_frames, every, points_topic, pose_topic, fixed_frame, no_rerun, no_mcap
        )
        summary, paths = _run(log, out, cfg, force=force)
        console.print(results_table(f"hfrecon process: {log.name}", _rows(summary, paths)))


def _apply_flags(cfg, max_frames, every, points_topic, pose_topic, fixed_frame, no_rerun, no_mcap):
    """Command-line flags win over the pipeline files and --set (validated on assignment)."""
    if max_frames is not None:
        cfg.max_frames = max_frames
    if every is not None:
        cfg.output.every = every
    for key, value in (
        ("points_topic", points_topic),
        ("pose_topic", pose_topic),
        ("fixed_frame", fixed_frame),
    ):
        if value is not None:
            setattr(cfg.input, key, value)
    if no_rerun:
        cfg.output.rerun = False
    if no_mcap:
        cfg.output.mcap = False


def _run(log: Path, out: Path | None, cfg, *, force: bool):
    """Build the source, pipeline and sinks, run them under the progress bar, write the summary."""
    import time

    from hfrecon.config import to_toml
    from hfrecon.errors import InputError
    from hfrecon.io.atomic import interrupts_remove_partials, write_text
    from hfrecon.io.mcap_source import FrameSource
    from hfrecon.io.run_folder import RunPaths, make_run_folder, write_summary
    from hfrecon.pipeline import ReconPipeline

    t0 = time.perf_counter()
    if not log.is_file():
        raise InputError(f"{log}: no such file")
    source = FrameSource.from_config(log, cfg.input)
    pipe = ReconPipeline.from_config(cfg)  # loads the prior before any file is created
    stem = cfg.output.name or log.stem
    paths = RunPaths(make_run_folder(out, stem, force=force), stem)
    with interrupts_remove_partials():
        write_text(paths.config, to_toml(cfg))
        sinks = _sinks(cfg, paths, pipe, world_frame=cfg.input.fixed_frame or "map")
        setup_s = time.perf_counter() - t0  # reading the log's index, loading the prior
        with _progress(source) as on_frame:
            report = pipe.run(
                source,
                sinks,
                max_frames=cfg.max_frames,
                on_frame=on_frame,
                log_duration_s=source.duration_s if cfg.max_frames is None else None,
            )
        outputs = {name: path for name, path in _outputs(cfg, paths).items() if path.exists()}
        summary = write_summary(
            paths,
            log=log,
            cfg=cfg,
            report=report,
            sink_timings=sinks.timings_s,
            outputs=outputs,
            setup_s=setup_s,
        )
    return summary, paths


def _outputs(cfg, paths) -> dict:
    return paths.outputs(rerun=cfg.output.rerun, mcap=cfg.output.mcap)


def _sinks(cfg, paths, pipe, *, world_frame: str):
    """The configured sinks as one CompositeSink (viewer sinks import their SDKs lazily)."""
    from hfrecon.io.sinks import CompositeSink, GridFileSink

    sinks = {}
    try:
        if cfg.output.rerun:
            from hfrecon.io.rerun_sink import RerunSink

            sinks["rerun"] = RerunSink(
                paths.rrd,
                pipe.target,
                resolution=cfg.workspace.resolution,
                display_threshold=cfg.output.display_threshold,
                name=paths.stem,
            )
        if cfg.output.mcap:
            from hfrecon.io.mcap_sink import McapSink

            sinks["mcap"] = McapSink(
                paths.mcap,
                pipe.target,
                display_threshold=cfg.output.display_threshold,
                world_frame=world_frame,
            )
    except BaseException:
        for sink in sinks.values():
            sink.abort()
        raise
    sinks["files"] = GridFileSink(
        paths.npz, paths.ply, pipe.workspace, mesher=pipe.mesher, scene_ply_path=paths.scene_ply
    )
    return CompositeSink(sinks)


class _progress:
    """A rich progress bar over the log's duration: frames, frames/s, ETA."""

    def __init__(self, source) -> None:
        self.start_ns = source.start_ns
        self.total_s = max(source.duration_s, 1e-9)

    def __enter__(self):
        import time

        from rich.progress import (
            BarColumn,
            Progress,
            TaskProgressColumn,
            TextColumn,
            TimeElapsedColumn,
            TimeRemainingColumn,
        )

        self.progress = Progress(
            TextColumn("[bold]processing"),
            BarColumn(),
            TaskProgressColumn(),
            TextColumn("{task.fields[frames]} frames"),
            TextColumn("{task.fields[fps]:.1f} frames/s"),
            TimeElapsedColumn(),
            TextColumn("ETA"),
            TimeRemainingColumn(),
            console=console,
            transient=True,
        )
        self.progress.__enter__()
        self.task = self.progress.add_task("process", total=self.total_s, frames=0, fps=0.0)
        self.t0 = time.perf_counter()
        self.frames = 0

        def on_frame(result) -> None:
            self.frames += 1
            dt = max(time.perf_counter() - self.t0, 1e-9)
            done = (result.frame.stamp_ns - self.start_ns) * 1e-9
            self.progress.update(
                self.task, completed=done, frames=self.frames, fps=self.frames / dt
            )

        return on_frame

    def __exit__(self, *exc) -> None:
        self.progress.__exit__(*exc)


_SKIP_COUNTS = ("skipped", "empty", "nonfinite", "duplicate", "dropped", "malformed", "out_of")


def _rows(summary: dict, paths) -> list[tuple[str, str]]:
    counts, timings = summary["counts"], summary["timings_s"]
    src = summary["input"]["source"]
    skipped = {k: v for k, v in src.items() if k.startswith(_SKIP_COUNTS) and v}
    if src.get("warnings"):
        skipped["warnings"] = len(src["warnings"])
    rows = [
        ("run folder", str(paths.folder)),
        ("frames", f"{counts['frames']} processed, {counts['output_frames']} with grids"),
        ("skipped / warnings", ", ".join(f"{k}={v}" for k, v in skipped.items()) or "none"),
        ("points", f"{counts['points_kept']} kept of {counts['points_in']}"),
        ("target cloud", f"{counts['target_points']} voxels, prior ran {counts['prior_runs']}x"),
        ("hilbert anchors", str(counts["anchors"])),
        ("log duration", f"{summary['input']['duration_s']:.1f} s"),
        ("wall time", f"{summary['wall_s']:.1f} s (+ {summary['setup_s']:.1f} s set-up)"),
        (
            "real-time factor",
            f"{summary['real_time_factor']:.2f} (log / wall; "
            f"{summary['cpu_real_time_factor']:.2f} log / CPU {summary['cpu_s']:.1f} s)",
        ),
        ("time per stage", ", ".join(f"{k} {v:.2f}s" for k, v in _top(timings))),
    ]
    rows += [(name, path) for name, path in summary["outputs"].items()]
    return rows


def _top(timings: dict[str, float]) -> list[tuple[str, float]]:
    return sorted(timings.items(), key=lambda kv: -kv[1])
