"""`hfrecon target LOG`: find the target in a log's measured points and write a target file."""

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
    """Add `target` to the app."""

    @app.command("target")
    def target(
        log: Path = typer.Argument(..., help="Log to find the target in."),
        near: tuple[float, float] | None = typer.Option(
            None, "--near", metavar="X Y", help="Look only around this world point (x y, m)."
        ),
        radius: float = typer.Option(
            15.0, "--radius", min=0.1, help="Radius of the --near circle, m."
        ),
        out: Path | None = typer.Option(
            None, "--out", "-o", help="Target file to write (default: <log>.target.toml)."
        ),
        force: bool = typer.Option(False, "--force", help="Overwrite an existing target file."),
        nose_tail: bool = typer.Option(
            True,
            "--nose-tail/--no-nose-tail",
            help="Tell the nose from the tail (the prior's likelihood and the taper must agree) "
            "and search a one-sided view's frame by the prior's gate (when the prior applies).",
        ),
        pipeline: list[Path] = PipelineOpt,
        set_: list[str] = SetOpt,
        points_topic: str | None = PointsTopicOpt,
        pose_topic: str | None = PoseTopicOpt,
        fixed_frame: str | None = FixedFrameOpt,
    ) -> None:
        """Estimate the target's box, heading and plane of symmetry from the measured points
        (seabed plane, largest cluster above it, mirror-consistency search) and write them as
        a target file `process` reads, with a confidence per quantity, plus a PNG beside it."""
        from hfrecon.atomic import write_text
        from hfrecon.errors import OutputError
        from hfrecon.target_detect import detect_in_log
        from hfrecon.target_detect.picture import save_picture
        from hfrecon.target_detect.target_file import target_toml

        cfg = resolve_config(pipeline, set_)
        for key, value in (
            ("points_topic", points_topic),
            ("pose_topic", pose_topic),
            ("fixed_frame", fixed_frame),
        ):
            if value is not None:
                setattr(cfg.input, key, value)
        dest = Path(out) if out is not None else Path(log).with_suffix(".target.toml")
        picture = dest.with_suffix(".png")
        for p in (dest, picture):
            if p.exists() and not force:
                raise OutputError(f"{p} exists: pass --force to overwrite it")
        if not Path(log).exists():
            from hfrecon.errors import InputError

            raise InputError(f"{log}: no such file")
        det = detect_in_log(Path(log), cfg, near=near, radius=radius if near else None)
        if nose_tail:
            from hfrecon.target_detect.nose_tail import resolve_with_prior

            det = resolve_with_prior(det, cfg)
        write_text(dest, target_toml(det, Path(log)))
        save_picture(det, picture, f"hfrecon target: {Path(log).name}")
        rows = [
            ("target file", str(dest)),
            ("picture", str(picture)),
            ("centre", _fmt(det.center) + " m"),
            ("size", _fmt(det.size) + " m"),
            ("rpy", _fmt(det.rpy_deg) + " deg" + _nose(det)),
            ("points", ", ".join(f"{k} {v}" for k, v in det.counts.items())),
            ("confidence", ", ".join(f"{k} {v:.2f}" for k, v in det.confidence.items())),
        ]
        console.print(results_table(f"hfrecon target: {Path(log).name}", rows))


def _fmt(v) -> str:
    return "[" + ", ".join(f"{x:.2f}" for x in v) + "]"


def _nose(det) -> str:
    if det.nose_tail == "resolved":
        return f" (nose/tail resolved, likelihood and taper agree: {det.nose_tail_note})"
    return f" (nose/tail ambiguous, yaw modulo 180: {det.nose_tail_note})"
