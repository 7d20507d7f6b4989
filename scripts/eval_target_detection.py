"""The target detection's error against the true target files: centre (m), heading (deg, modulo
180: nose and tail are not told apart; and the signed heading incl. nose/tail after the prior's
test in --fused runs), size (% per axis, and the mean), symmetry-plane angle (deg).

Usage: python3 scripts/eval_target_detection.py [--suite DIR] [--cache DIR] [--json FILE]
[--set KEY=VALUE ...] [--prior] [--fused OUT [--true-runs DIR | --true-f FILE]] [LOG.mcap ...]
(default logs: the sample logs with a target file and work/suite-dev/*.mcap; `--suite DIR`: every
`DIR/*.mcap` with a target file, i.e. the whole campaign's logs).

--cache DIR: the logs' measured points (`log_points`) are kept in DIR/<dive>.points.npz and read
from there next time (the detection alone is then seconds a dive).
--set: config overrides for the detection (and the --fused runs), e.g. detect.unseen_half=false.
--json FILE: every row (errors, confidences, fused F, the gate's decision) as JSON.
--prior (implied by --fused): the nose/tail step as `process --detect-target` runs it (the
prior's likelihood and the taper, the axis, the frame search when on); the errors after it,
the heading with its nose, the verdict, and "resolved on N, wrong when resolved on M".
--true-f FILE: {dive: fused F with the true target} (JSON) instead of --true-runs.
--fused OUT: also the fused F-score (surface, default 3 cells) of `process --detect-target` on a
copy of each log with only its truth beside it (runs under OUT/detected/<dive>), against the run
with the true target (the `<dive>.eval.json` under --true-runs DIR, e.g. a `hfrecon batch` of the
suite; else a run under OUT/true/<dive>); default config plus --set, no .rrd/.mcap. A detected
run whose box (before nose/tail) and config equal the stored one's (OUT/detected/<dive>.key.json)
is not run again: its stored F is reused.
--swap Q,Q,... (with --fused): which detected quantity costs the F: the detected box (after the
nose/tail step) with ONE quantity replaced by the true one, run and scored like the detected
run (under OUT/swap-<Q>/), per Q of: centre (xyz), plane (the centre's offset across the true
heading only), z (its height only), heading (the true roll/pitch/yaw, nose included), roll (the
true roll and pitch, the detected yaw and nose), yaw (the true yaw, the detected roll, pitch and
nose), size."""

from __future__ import annotations

import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

from hfrecon.config import TargetConfig, load_config, read_toml
from hfrecon.geometry import rpy_matrix
from hfrecon.target_detect.detector import Detector
from hfrecon.target_detect.log_points import log_points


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
        # signed: the detected centre's offset from the true one across the true heading
        # (the plane of symmetry's offset) and up the true z (the height of the frame)
        "plane_m": float((np.asarray(det.center) - np.asarray(true["center"])) @ R_t[:, 1]),
        "centre_z_m": float((np.asarray(det.center) - np.asarray(true["center"])) @ R_t[:, 2]),
    }


def heading_signed(rpy_deg, true: dict) -> float:
    """Heading error (deg, 0..180) with the nose: 180 = nose and tail swapped."""
    rpy_t = true.get("rpy_deg", (0.0, 0.0, 0.0))
    return abs((float(rpy_deg[2]) - float(rpy_t[2]) + 180.0) % 360.0 - 180.0)


def cached_points(log: Path, cfg, cache: Path | None):
    """The log's thinned world points and origins (from the cache when there)."""
    if cache is None:
        return log_points(log, cfg, voxel=cfg.detect.thin_voxel)
    f = cache / f"{log.stem}.points.npz"
    if f.is_file():
        z = np.load(f)
        if float(z["voxel"]) == cfg.detect.thin_voxel:
            return z["points"], z["origins"]
    pts, org = log_points(log, cfg, voxel=cfg.detect.thin_voxel)
    cache.mkdir(parents=True, exist_ok=True)
    tmp = cache / f".{log.stem}.points.npz"
    np.savez(tmp, points=pts, origins=org, voxel=cfg.detect.thin_voxel)
    os.replace(tmp, f)
    return pts, org


def true_fscore(log: Path, true_runs: Path | None) -> float | None:
    """The stored fused F of the run with the true target (None when not there)."""
    if true_runs is None:
        return None
    for f in sorted(true_runs.rglob(f"{log.stem}.eval.json")):
        return float(json.loads(f.read_text())["methods"]["fused"]["surface"]["fscore"])
    return None


def fused_f(log: Path, out: Path, true_runs: Path | None, sets: list[str], det, f_table) -> dict:
    """Fused F with the true target and with the detected one `det` (after the prior's nose/tail
    and frame steps; and the detected run's gate and final heading) of one log; `f_table`:
    {dive: F with the true target} (--true-f), else --true-runs."""
    from hfrecon.evaluation.scoring import evaluate_run
    from hfrecon.run import reconstruct

    cfg = load_config([], ["output.rerun=false", "output.mcap=false", *sets])
    f_true = f_table.get(log.stem) if f_table else true_fscore(log, true_runs)
    if f_true is None and (true_runs is not None or f_table):
        f_true = float("nan")  # not (yet) in the campaign's runs: not made here
    if f_true is None:
        stored = out / "true" / log.stem / "true.json"
        if stored.is_file():
            f_true = json.loads(stored.read_text())["f"]
        else:
            run = reconstruct(log, cfg, out / "true" / log.stem, force=True)
            f_true = evaluate_run(run.folder).report["methods"]["fused"]["surface"]["fscore"]
            stored.write_text(json.dumps({"f": f_true}))
    final = json.loads(json.dumps([det.center, det.rpy_deg, det.size]))
    key = {"final": final, "set": sets}
    key_file = out / "detected" / f"{log.stem}.key.json"
    if key_file.is_file():
        old = json.loads(key_file.read_text())
        k = old.get("key", {})
        was = k.get("final") or [k["box"][0], old["result"]["rpy_final"], k["box"][2]]
        if was == final and k.get("set") == sets:
            return old["result"] | {"f_true": float(f_true), "reused": True}
    copy = out / "logs" / log.stem
    copy.mkdir(parents=True, exist_ok=True)
    for suffix in (".mcap", ".truth.npz"):  # the target file stays behind
        link = copy / (log.stem + suffix)
        if not link.exists():
            os.symlink(log.with_suffix(suffix).resolve(), link)
    # the detected box as the run's target: what `process --detect-target` runs with
    found = {"center": det.center, "rpy_deg": det.rpy_deg, "size": det.size}
    found |= {"symmetry_normal": (0.0, 1.0, 0.0), "symmetry_offset": 0.0}
    target = TargetConfig.model_validate(cfg.target.model_dump() | found)
    run = reconstruct(
        copy / log.name, cfg.model_copy(update={"target": target}), out / "detected" / log.stem,
        force=True,
    )  # fmt: skip
    f_det = evaluate_run(run.folder).report["methods"]["fused"]["surface"]["fscore"]
    summary = json.loads((run.folder / f"{log.stem}.summary.json").read_text())
    gate = (summary.get("prior_gate") or {}).get("final") or {}
    result = {
        "f_det": float(f_det),
        "gate_decision": gate.get("decision"),
        "gate_weight": gate.get("weight"),
        "gate_score": gate.get("score"),
        "rpy_final": list(det.rpy_deg),
        "nose_tail": det.nose_tail,
        "nose_tail_note": det.nose_tail_note,
    }
    key_file.write_text(json.dumps({"key": key, "result": result}))
    return result | {"f_true": float(f_true), "reused": False}


SWAPS = ("centre", "plane", "z", "heading", "roll", "yaw", "size")


def swapped(det, true: dict, q: str):
    """`det` (center, rpy_deg, size) with the quantity `q` (one of SWAPS) taken from `true`."""
    from types import SimpleNamespace

    c, rpy, size = np.asarray(det.center, float), tuple(det.rpy_deg), tuple(det.size)
    R_t = rpy_matrix(np.asarray(true.get("rpy_deg", (0.0, 0.0, 0.0)), float))
    dc = c - np.asarray(true["center"], float)
    if q == "centre":
        c = c - dc
    elif q in ("plane", "z"):
        axis = R_t[:, 1 if q == "plane" else 2]
        c = c - float(dc @ axis) * axis
    elif q == "heading":
        rpy = tuple(float(v) for v in true.get("rpy_deg", (0.0, 0.0, 0.0)))
    elif q in ("roll", "yaw"):
        rpy = _split_rpy(rpy, tuple(true.get("rpy_deg", (0.0, 0.0, 0.0))), q)
    elif q == "size":
        size = tuple(float(v) for v in true["size"])
    else:
        raise SystemExit(f"--swap: {q!r} is not one of {', '.join(SWAPS)}")
    return SimpleNamespace(
        center=tuple(float(v) for v in c), rpy_deg=rpy, size=size,
        nose_tail=det.nose_tail, nose_tail_note=f"true {q}",
    )  # fmt: skip


def _split_rpy(det_rpy: tuple, true_rpy: tuple, q: str) -> tuple:
    """The detected rpy with only its roll and pitch ("roll") or its yaw ("yaw") true; the
    detected nose is kept (a yaw 180 deg off the true one keeps its 180, and then the true
    roll and pitch change sign: the same tilt of the box in the world)."""
    d_yaw, t_yaw = float(det_rpy[2]), float(true_rpy[2])
    flip = abs((d_yaw - t_yaw + 180.0) % 360.0 - 180.0) > 90.0
    if q == "roll":
        s = -1.0 if flip else 1.0
        return (s * float(true_rpy[0]), s * float(true_rpy[1]), d_yaw)
    return (float(det_rpy[0]), float(det_rpy[1]), t_yaw + (180.0 if flip else 0.0))


def _take(argv: list[str], flag: str) -> tuple[str | None, list[str]]:
    if flag not in argv:
        return None, argv
    i = argv.index(flag)
    return argv[i + 1], argv[:i] + argv[i + 2 :]


def main(argv: list[str]) -> int:
    if {"-h", "--help"} & set(argv):
        print(__doc__)
        return 0
    sets: list[str] = []
    while "--set" in argv:
        s, argv = _take(argv, "--set")
        sets.append(str(s))
    out_s, argv = _take(argv, "--fused")
    true_s, argv = _take(argv, "--true-runs")
    cache_s, argv = _take(argv, "--cache")
    json_s, argv = _take(argv, "--json")
    suite_s, argv = _take(argv, "--suite")
    true_f_s, argv = _take(argv, "--true-f")
    swap_s, argv = _take(argv, "--swap")
    swaps = [q for q in (swap_s or "").split(",") if q]
    do_prior = "--prior" in argv
    argv = [a for a in argv if a != "--prior"]
    out = Path(out_s) if out_s else None
    true_runs = Path(true_s) if true_s else None
    cache = Path(cache_s) if cache_s else None
    logs = [Path(a) for a in argv]
    if suite_s:
        found = sorted(Path(suite_s).glob("*.mcap"))
        logs += [p for p in found if p.with_suffix(".target.toml").is_file()]
    if not logs:
        logs = [
            Path("sample_logs/side_pass.mcap"),
            Path("sample_logs/orbit.mcap"),
            *sorted(Path("work/suite-dev").glob("*.mcap")),
        ]
    f_table = None
    if true_f_s:  # {dive: fused F with the true target}, e.g. from docs/target.md's table
        f_table = {str(k): float(v) for k, v in json.loads(Path(true_f_s).read_text()).items()}
    cfg = load_config([], sets)
    detector = Detector.from_config(cfg.detect)
    with_prior = (do_prior or out is not None) and "prior" in cfg.fusion.experts
    cols = ("centre_m", "centre_xy_m", "heading_deg", "size_x_pct", "size_y_pct", "size_z_pct")
    cols += ("size_mean_abs_pct", "sym_plane_deg", "plane_m", "centre_z_m")
    pcols = ("centre_m", "plane_m", "centre_z_m", "heading_deg", "size_mean_abs_pct")
    pcols += ("sym_plane_deg",)
    head = " | ".join(cols) + " | symmetry conf | s |"
    n_cols = len(cols) + 3
    if with_prior:
        head += " after: " + " | ".join(pcols) + " | heading w/ nose | nose/tail | nose right |"
        n_cols += len(pcols) + 3
    if out is not None:
        head += " F true | F detected | dF | gate (detected) |"
        n_cols += 4
    print("| dive | " + head)
    print("|" + "---|" * n_cols)
    rows = []
    for log in logs:
        true = read_toml(log.with_suffix(".target.toml"))["target"]
        t0 = time.perf_counter()
        pts, org = cached_points(log, cfg, cache)
        det = detector(pts, origins=org)
        e = errors(det, true) | {"dive": log.stem, "confidence": det.confidence}
        e |= {"center": det.center, "rpy_deg": det.rpy_deg, "size": det.size}
        vals = " | ".join(f"{e[c]:.2f}" for c in cols)
        sym = det.confidence["symmetry"]
        extra = ""
        if with_prior:  # as `process --detect-target` does
            from hfrecon.target_detect.nose_tail import resolve_with_prior

            det = resolve_with_prior(det, cfg)
            after = errors(det, true)
            hn = heading_signed(det.rpy_deg, true)
            e |= {"after": after, "heading_nose_deg": hn, "nose_right": bool(hn < 90.0)}
            e |= {"nose_tail": det.nose_tail, "nose_tail_note": det.nose_tail_note}
            e |= {"final": [det.center, det.rpy_deg, det.size]}
            extra += " " + " | ".join(f"{after[c]:.2f}" for c in pcols)
            extra += f" | {hn:.1f} | {det.nose_tail} | {'yes' if hn < 90.0 else 'NO'} |"
        if out is not None:
            r = fused_f(log, out, true_runs, sets, det, f_table)
            e |= r
            g = (
                f"{r['gate_decision']} {r['gate_score']:.2f}"
                if r["gate_score"] is not None
                else "-"
            )
            extra += (
                f" {r['f_true']:.3f} | {r['f_det']:.3f} | {r['f_det'] - r['f_true']:+.3f} | {g} |"
            )
            for q in swaps:  # the F with one quantity true
                alt = swapped(det, true, q)
                fq = fused_f(log, out / f"swap-{q}", true_runs, sets, alt, f_table)
                e[f"f_swap_{q}"] = fq["f_det"]
                extra += f" true {q}: {fq['f_det']:.3f} ({fq['f_det'] - r['f_det']:+.3f}) |"
        dt = time.perf_counter() - t0
        rows.append(e)
        print(f"| {log.stem} | {vals} | {sym:.2f} | {dt:.1f} |{extra}", flush=True)
        if json_s:
            Path(json_s).write_text(json.dumps(rows, indent=1))
    med = {c: float(np.median([abs(r[c]) for r in rows])) for c in cols}
    print("| median of abs | " + " | ".join(f"{med[c]:.2f}" for c in cols) + " | | |")
    worst = {c: float(np.max([abs(r[c]) for r in rows])) for c in cols}
    print("| worst of abs | " + " | ".join(f"{worst[c]:.2f}" for c in cols) + " | | |")
    if with_prior:
        am = {c: float(np.mean([abs(r["after"][c]) for r in rows])) for c in pcols}
        gm = {c: float(np.mean([abs(r[c]) for r in rows])) for c in pcols}
        print("mean of abs, geometric / after the prior: " + ", ".join(
            f"{c} {gm[c]:.2f} / {am[c]:.2f}" for c in pcols))  # fmt: skip
        res = [r for r in rows if r["nose_tail"] == "resolved"]
        wrong = [r["dive"] for r in res if not r["nose_right"]]
        right_all = sum(r["nose_right"] for r in rows)
        print(f"nose/tail: resolved on {len(res)} of {len(rows)}, wrong when resolved on "
              f"{len(wrong)} {wrong}; nose right on {right_all} of {len(rows)}")  # fmt: skip
    if out is not None:
        ft = float(np.mean([r["f_true"] for r in rows]))
        fd = float(np.mean([r["f_det"] for r in rows]))
        ok = sum(r["f_det"] >= r["f_true"] - 0.02 for r in rows)
        print(f"mean fused F: true {ft:.3f}, detected {fd:.3f} ({fd - ft:+.3f}); "
              f"within 0.02 (or above) on {ok} of {len(rows)}")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
