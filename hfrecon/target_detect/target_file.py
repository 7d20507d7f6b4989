"""A detection as a target file (the `[target]` table `process` reads; the confidences as
comments, which `process` skips) and as the summary's `target.detected` record."""

from __future__ import annotations

from pathlib import Path

from hfrecon.target_detect.fit import Detection


def _vec(v) -> str:
    return "[" + ", ".join(f"{x:.4f}" for x in v) + "]"


def target_toml(det: Detection, log: Path) -> str:
    """The target file's text."""
    conf = ", ".join(f"{k} {v:.2f}" for k, v in det.confidence.items())
    counts = ", ".join(f"{k} {v}" for k, v in det.counts.items())
    return "\n".join(
        [
            f"# target detected by `hfrecon target` in {Path(log).name} from its measured points",
            f"# confidence (0-1): {conf}",
            f"# points: {counts}",
            *_nose_tail_lines(det),
            f"# seabed plane: normal {_vec(det.seabed_normal)}, offset {det.seabed_offset:.4f}",
            f"# footprint long axis: yaw {det.footprint_yaw_deg:.2f} deg",
            "[target]",
            f"center = {_vec(det.center)}",
            f"rpy_deg = {_vec(det.rpy_deg)}",
            f"size = {_vec(det.size)}",
            "symmetry_normal = [0.0, 1.0, 0.0]",
            "symmetry_offset = 0.0",
            "",
        ]
    )


def _nose_tail_lines(det: Detection) -> list[str]:
    if det.nose_tail == "resolved":
        return [f"# nose/tail: resolved, likelihood and taper agree ({det.nose_tail_note})"]
    return [
        "# nose/tail: ambiguous (the heading is known modulo 180 deg; the plane of symmetry",
        f"# does not tell the nose from the tail; {det.nose_tail_note})",
    ]


def detection_record(det: Detection) -> dict:
    """What the summary says about a detected target."""
    return {
        "center": list(det.center),
        "rpy_deg": list(det.rpy_deg),
        "size": list(det.size),
        "confidence": {k: round(v, 4) for k, v in det.confidence.items()},
        "counts": dict(det.counts),
        "nose_tail": det.nose_tail,
        "nose_tail_note": det.nose_tail_note,
    }
