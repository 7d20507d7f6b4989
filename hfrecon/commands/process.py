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
        detect_target: bool = typer.Option(
            False,
            "--detect-target",
            help="Without a target box or X.target.toml: find the target in the log's points.",
        ),
        refine_target: bool = typer.Option(
            False,
            "--refine-target",
            help="Detect the given target box again near itself and say how far it moved.",
        ),
    ) -> None:
        """Run the Hilbert map and the shape prior frame by frame, fuse them and write the
        recording (.rrd), the Foxglove MCAP, the fused grids (.npz), the mesh (.ply) and a
        summary into one run folder. The target box comes from the pipeline files or --set
        (target.center, target.size); without one, LOG's X.target.toml beside it is used."""
        cfg = resolve_config(pipeline, set_)
        _apply_flags(
            cfg, max_frames, every, points_topic, pose_topic, fixed_frame, no_rerun, no_mcap
        )
        from hfrecon.run import reconstruct

        with _progress() as bar:
            run = reconstruct(
                log,
                cfg,
                out,
                force=force,
                on_frame=bar.on_frame,
                on_start=bar.on_start,
                detect_target=detect_target,
                refine_target=refine_target,
            )
        console.print(results_table(f"hfrecon process: {log.name}", _rows(run)))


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


class _progress:
    """A spinner while the log's index is read and the prior loads, then a progress bar over the
    log's duration: frames, frames/s, ETA. Only on a terminal (a pipe or a log file gets the
    results table alone, not a blank line from the cleared display)."""

    def __enter__(self):
        self.progress = None
        self.frames = 0
        if not console.is_terminal:
            return self

        from rich.progress import (
            BarColumn,
            Progress,
            SpinnerColumn,
            TaskProgressColumn,
            TextColumn,
            TimeElapsedColumn,
            TimeRemainingColumn,
        )

        self.progress = Progress(
            SpinnerColumn(),
            TextColumn("[bold]{task.description}"),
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
        self.task = self.progress.add_task(
            "reading the log's index, loading the prior", total=None, frames=0, fps=0.0
        )
        return self

    def on_start(self, start) -> None:
        """Set-up done: the bar runs over the log's duration from here."""
        import time

        self.start_ns = start.start_ns
        self.t0 = time.perf_counter()
        if self.progress is None:
            return
        total = max(start.duration_s, 1e-9)
        self.progress.reset(self.task, total=total, description="processing", frames=0, fps=0.0)

    def on_frame(self, result) -> None:
        import time

        self.frames += 1
        if self.progress is None:
            return
        dt = max(time.perf_counter() - self.t0, 1e-9)
        done = (result.frame.stamp_ns - self.start_ns) * 1e-9
        self.progress.update(self.task, completed=done, frames=self.frames, fps=self.frames / dt)

    def __exit__(self, *exc) -> None:
        if self.progress is not None:
            self.progress.__exit__(*exc)


_SKIP_COUNTS = ("skipped", "empty", "nonfinite", "duplicate", "dropped", "malformed", "out_of")


def _rows(run) -> list[tuple[str, str]]:
    from hfrecon.io.fls_stats import table_rows

    summary = run.summary
    counts, timings = summary["counts"], summary["timings_s"]
    src = summary["input"]["source"]
    skipped = {k: v for k, v in src.items() if k.startswith(_SKIP_COUNTS) and v}
    if src.get("warnings"):
        skipped["warnings"] = len(src["warnings"])
    rows = [
        ("run folder", str(run.folder)),
        ("target", _target_row(summary)),
        ("frames", f"{counts['frames']} processed, {counts['output_frames']} with grids"),
        ("skipped / warnings", ", ".join(f"{k}={v}" for k, v in skipped.items()) or "none"),
        *table_rows(src),
        ("points", f"{counts['points_kept']} kept of {counts['points_in']}"),
        ("target cloud", f"{counts['target_points']} voxels, prior ran {_prior_runs(counts)}"),
        *_gate_rows(summary),
        ("hilbert anchors", str(counts["anchors"])),
        ("log duration", f"{summary['input']['duration_s']:.1f} s"),
        (
            "wall time",
            f"{summary['wall_s']:.1f} s (+ {summary['setup_s']:.1f} s set-up, "
            f"{summary.get('imports_s', 0.0):.1f} s imports)",
        ),
        (
            "real-time factor",
            f"{summary['real_time_factor']:.2f} (log / wall; "
            f"{summary['cpu_real_time_factor']:.2f} log / CPU {summary['cpu_s']:.1f} s)",
        ),
        ("time per stage", ", ".join(f"{k} {v:.2f}s" for k, v in _top(timings))),
    ]
    rows += [(name, path) for name, path in summary["outputs"].items()]
    return rows


def _prior_runs(counts: dict) -> str:
    """'3x (2 previews)': the prior runs, the live view's previews among them."""
    previews = counts.get("prior_previews", 0)
    rerun = ", the last again in full" if counts.get("prior_rerun") else ""
    return f"{counts['prior_runs']}x" + (f" ({previews} previews{rerun})" if previews else "")


def _gate_rows(summary: dict) -> list[tuple[str, str]]:
    """The prior's applicability gate: the last prior run's decision, every run's weight."""
    gate = summary.get("prior_gate")
    if not gate:
        return []
    from hfrecon.prior.gate import decision_line

    line = decision_line(gate["final"]) if "score" in gate["final"] else gate["final"]["decision"]
    if len(gate["runs"]) > 1:
        line += "; weight per prior run: " + ", ".join(f"{r['weight']:.2f}" for r in gate["runs"])
    return [("prior gate", line)]


def _target_row(summary: dict) -> str:
    t = summary["config"]["target"]
    where = summary.get("target", {}).get("file")
    box = f"centre {t['center']}, size {t['size']}, rpy {t['rpy_deg']} deg"
    detected = summary.get("target", {}).get("detected")
    if detected and "moved" in detected:
        m = detected["moved"]
        size = ", ".join(f"{v:+.1f}" for v in m["size_pct"])
        src = f"{Path(where).name} (beside the log)" if where else "the configured box"
        return (
            f"{src} refined in the log's points: {box}; moved centre {m['centre_m']:.2f} m, "
            f"heading {m['heading_deg']:.1f} deg, size [{size}] %"
        )
    if where:
        return f"{Path(where).name} (beside the log): {box}"
    if detected:
        conf = ", ".join(f"{k} {v:.2f}" for k, v in detected["confidence"].items())
        nose = f"nose/tail {detected.get('nose_tail', 'ambiguous')}"
        return f"detected in the log's points: {box} ({nose}; confidence {conf})"
    return f"as configured: {box}"


def _top(timings: dict[str, float]) -> list[tuple[str, float]]:
    return sorted(timings.items(), key=lambda kv: -kv[1])
