"""`hfrecon info LOG`: topics, time span, detected sources and the TF tree of a log."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.markup import escape
from rich.text import Text

from hfrecon.commands._common import (
    FixedFrameOpt,
    PointsTopicOpt,
    PoseTopicOpt,
    console,
    err_console,
    results_table,
)


def register(app: typer.Typer) -> None:
    """Add `info` to the app."""

    @app.command("info")
    def info(
        log: Path = typer.Argument(
            ..., help="Log to describe: .mcap, ROS 2 bag folder (metadata.yaml) or ROS 1 .bag."
        ),
        points_topic: str | None = PointsTopicOpt,
        pose_topic: str | None = PoseTopicOpt,
        fixed_frame: str | None = FixedFrameOpt,
    ) -> None:
        """Print the log's topics (schema, encoding, count, rate), its time span, the point-cloud
        and pose sources `process` would use, and the TF frame tree."""
        from hfrecon.io.log_info import summarise_log

        s = summarise_log(
            log, points_topic=points_topic, pose_topic=pose_topic, fixed_frame=fixed_frame
        )
        console.print(_topics_table(s))
        if s.tf_edges:
            console.print(_tf_table(s))
        console.print(results_table(f"hfrecon info: {s.path.name}", _rows(s)))
        for line in ([s.stop.describe()] if s.stop else []) + s.notes:
            warning = f"[yellow]warning:[/] {escape(line)}"
            err_console.print(warning, highlight=False, soft_wrap=True)


def _topics_table(s):
    from rich import box
    from rich.table import Table

    from hfrecon.io.log_info import rate_hz

    # a light box keeps full schema names on an 80-column terminal
    t = Table(title="topics", title_justify="left", box=box.SIMPLE_HEAD, pad_edge=False)
    for col in ("topic", "schema", "encoding", "msgs", "Hz", "span s"):
        right = col in ("msgs", "Hz", "span s")
        t.add_column(col, justify="right" if right else "left", overflow="fold")
    for i in s.topics:
        rate = rate_hz(i)
        span = (i.last_ns - i.first_ns) / 1e9 if i.first_ns is not None else 0.0
        t.add_row(
            i.topic,
            i.schema,
            i.message_encoding,
            str(i.count),
            "-" if rate is None else f"{rate:.2f}",
            f"{span:.2f}",
        )
    return t


def _tf_table(s):
    from rich.table import Table

    t = Table(title="TF tree", title_justify="left")
    t.add_column("parent")
    t.add_column("child")
    t.add_column("kind")
    for parent, child, static in s.tf_edges:
        t.add_row(parent, child, "static" if static else "dynamic")
    return t


def _rows(s) -> list[tuple[str, str | Text]]:
    from datetime import datetime, timezone

    start = "-" if s.start_ns is None else f"{s.start_ns / 1e9:.3f}"
    end = "-" if s.end_ns is None else f"{s.end_ns / 1e9:.3f}"
    rows: list[tuple[str, str | Text]] = [
        ("file", f"{s.path} ({s.size / 2**20:.1f} MiB)"),
        ("time span", f"{start} .. {end} s ({s.duration_s:.2f} s)"),
    ]
    if s.start_ns is not None:
        utc = datetime.fromtimestamp(s.start_ns / 1e9, tz=timezone.utc)
        rows.append(("starts at", utc.strftime("%Y-%m-%d %H:%M:%S UTC")))
    c = s.choice
    if c is None:
        rows += [(f"FLS image {topic}", line) for topic, line in s.images.items()]
        rows.append(("sources", Text(str(s.choice_error), style="red")))
        return rows
    if c.pose_mode == "tf":
        pose = f"TF tree: {', '.join(c.tf_topics)} ({c.why})"
    else:
        extra = f" + static TF ({', '.join(c.static_topics)})" if c.static_topics else ""
        pose = f"{c.pose_topic}{extra} ({c.why})"
    rows += [(f"FLS image {topic}", line) for topic, line in s.images.items()]
    rows += [
        ("points source", c.points_topic),
        ("sensor frame", s.sensor_frame or "-"),
        ("pose source", pose),
        (
            "fixed frame",
            s.fixed_frame or f"- ({s.cycle or 'no transform reaches the sensor frame'})",
        ),
    ]
    return rows
