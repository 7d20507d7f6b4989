"""The target detection's error against the true target files: centre (m), heading (deg, modulo
180: nose and tail are not told apart), size (% per axis, and the mean), symmetry-plane angle
(deg). Usage: python3 scripts/eval_target_detection.py [--fused OUT [--true-runs DIR]] [LOG.mcap
...] (default: the sample logs with a target file and work/suite-dev/*.mcap).

--fused OUT: also the fused F-score (surface, default 3 cells) of `process --detect-target` on a
copy of each log with only its truth beside it (runs under OUT/detected/<dive>), against the run
with the true target (DIR/<dive>/<dive>.eval.json when --true-runs has it, else a run under
OUT/true/<dive>); default config, no .rrd/.mcap."""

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


def fused_f(log: Path, out: Path, true_runs: Path | None) -> tuple[float, float]:
    """(fused F with the true target, with the detected one) of one log."""
    import json
    import os

    from hfrecon.evaluation.scoring import evaluate_run
    from hfrecon.run import reconstruct

    cfg = load_config([], ["output.rerun=false", "output.mcap=false"])
    stored = true_runs / log.stem / f"{log.stem}.eval.json" if true_runs else None
    if stored is not None and stored.is_file():
        f_true = json.loads(stored.read_text())["methods"]["fused"]["surface"]["fscore"]
    else:
        run = reconstruct(log, cfg, out / "true" / log.stem, force=True)
        f_true = evaluate_run(run.folder).report["methods"]["fused"]["surface"]["fscore"]
    copy = out / "logs" / log.stem
    copy.mkdir(parents=True, exist_ok=True)
    for suffix in (".mcap", ".truth.npz"):  # the target file stays behind
        link = copy / (log.stem + suffix)
        if not link.exists():
            os.symlink(log.with_suffix(suffix).resolve(), link)
    run = reconstruct(
        copy / log.name, cfg, out / "detected" / log.stem, force=True, detect_target=True
    )
    f_det = evaluate_run(run.folder).report["methods"]["fused"]["surface"]["fscore"]
    return float(f_true), float(f_det)


def main(argv: list[str]) -> int:
    out = true_runs = None
    if "--fused" in argv:
        i = argv.index("--fused")
        out, argv = Path(argv[i + 1]), argv[:i] + argv[i + 2 :]
    if "--true-runs" in argv:
        i = argv.index("--true-runs")
        true_runs, argv = Path(argv[i + 1]), argv[:i] + argv[i + 2 :]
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
        extra = ""
        if out is not None:
            f_true, f_det = fused_f(log, out, true_runs)
            extra = f" fused F true {f_true:.3f} detected {f_det:.3f} |"
        dt = time.perf_counter() - t0
        print(f"| {log.stem} | {vals} | {sym:.2f} | {dt:.1f} |{extra}", flush=True)
    med = {c: float(np.median([abs(r[c]) for r in rows])) for c in cols}
    print("| median of abs | " + " | ".join(f"{med[c]:.2f}" for c in cols) + " | | |")
    worst = {c: float(np.max([abs(r[c]) for r in rows])) for c in cols}
    print("| worst of abs | " + " | ".join(f"{worst[c]:.2f}" for c in cols) + " | | |")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
