"""The target detection's error against the true target files: centre (m), heading (deg, modulo
180: nose and tail are not told apart), size (% per axis, and the mean), symmetry-plane angle
(deg). Usage: python3 scripts/eval_target_detection.py [LOG.mcap ...] (default: the sample logs
with a target file and work/suite-dev/*.mcap)."""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

import numpy as np

from hfrecon.config import load_config, read_toml
from hfrecon.geometry import rpy_matrix
from hfrecon.target_detect import detect_in_log


def errors(det, true: dict) -> dict[str, float]:
    """The detection's errors against the true `[target]` table."""
    rpy_t = np.asarray(true.get("rpy_deg", (0.0, 0.0, 0.0)), float)
    R_t, R_d = rpy_matrix(rpy_t), rpy_matrix(det.rpy_deg)
    n_t = R_t @ np.asarray(true.get("symmetry_normal", (0.0, 1.0, 0.0)), float)
    n_d = R_d @ np.array([0.0, 1.0, 0.0])
    heading = abs((det.rpy_deg[2] - rpy_t[2] + 90.0) % 180.0 - 90.0)
    size_t = np.asarray(true["size"], float)
    size_pct = 100.0 * (np.asarray(det.size) - size_t) / size_t
    return {
        "centre_m": float(np.linalg.norm(np.asarray(det.center) - np.asarray(true["center"]))),
        "centre_xy_m": float(np.linalg.norm(np.subtract(det.center[:2], true["center"][:2]))),
        "heading_deg": heading,
        "size_x_pct": float(size_pct[0]),
        "size_y_pct": float(size_pct[1]),
        "size_z_pct": float(size_pct[2]),
        "size_mean_abs_pct": float(np.abs(size_pct).mean()),
        "sym_plane_deg": math.degrees(math.acos(min(1.0, abs(float(n_t @ n_d))))),
    }


def main(argv: list[str]) -> int:
    logs = [Path(a) for a in argv] or [
        Path("sample_logs/side_pass.mcap"),
        Path("sample_logs/orbit.mcap"),
        *sorted(Path("work/suite-dev").glob("*.mcap")),
    ]
    cfg = load_config([], [])
    cols = ("centre_m", "centre_xy_m", "heading_deg", "size_x_pct", "size_y_pct", "size_z_pct")
    cols += ("size_mean_abs_pct", "sym_plane_deg")
    print("| dive | " + " | ".join(cols) + " | symmetry conf | s |")
    print("|" + "---|" * (len(cols) + 3))
    rows = []
    for log in logs:
        true = read_toml(log.with_suffix(".target.toml"))["target"]
        t0 = time.perf_counter()
        det = detect_in_log(log, cfg)
        e = errors(det, true)
        rows.append(e)
        vals = " | ".join(f"{e[c]:.2f}" for c in cols)
        sym = det.confidence["symmetry"]
        print(f"| {log.stem} | {vals} | {sym:.2f} | {time.perf_counter() - t0:.1f} |", flush=True)
    med = {c: float(np.median([abs(r[c]) for r in rows])) for c in cols}
    print("| median of abs | " + " | ".join(f"{med[c]:.2f}" for c in cols) + " | | |")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
