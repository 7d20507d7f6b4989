"""The prior's gate with other flow settings, offline on every dive's final gate stream (issue 18):
which weights would move, and at what CPU cost, before any suite run.

    nice python3 scripts/screen_gate.py capture RUNS_DIR --out work/gate_streams.pkl
    nice python3 scripts/screen_gate.py screen work/gate_streams.pkl [--set prior.X=V ...]
        [--side work/cap_side/parts.pkl] [--draws 3]

`capture` rebuilds, per dive of a finished default suite run, the target cloud, target frame and
random stream that its last (in `batch`: only) gate received (`eval_gate.final_gate_stream`), and
the run's stored decision; `screen` runs the gate built from the default config with the `--set`
overrides on each stream, printing each encoder draw's score (up to `--draws`, the gate's draws
without its stop), the decision with the stop rule (`prior.gate_stop_margin`), the weight against
the run's, the score's difference from the run's at the same number of draws, and the gate's CPU
seconds (this thread). `--side` adds the side pass's gate runs captured by
`scripts/bench_flow_parts.py capture`. A dive whose weight is unchanged keeps its fused grid
bit for bit (the weight is the only gate output the fusion reads).

    nice python3 scripts/screen_gate.py boxes work/gate_streams.pkl [--only a,b]
        [--boxes true,yaw2,cy0.3,...] [--draws 3] [--json OUT] [--set prior.X=V ...]

`boxes` (issue 17: is the gate's decision robust to the box?) runs the default gate on each
captured stream under perturbed target boxes (`perturbed`: heading +-deg about the box's own
z, the top moved with the bottom kept, the centre moved along the box's x / y), the cloud
cropped to that box (+ the workspace margin) as the pipeline crops it, and prints per box the
points above the seabed, the decision (weight, score, draws) and, over `--draws` encoder draws
without the stop, the per-point values' statistics: the trimmed mean (the score) and its spread
over the draws, the share of points below the completion's mass level, their median and 0.25
quantile. A box changed less than its detection's error (det-16: 2 deg, 0.3 m, 0.6 m) should
not flip a decision.
"""

from __future__ import annotations

import argparse
import copy
import json
import pickle
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scripts"))


def source_shape(run) -> str:
    """The dive's simulated target: a primitive's name (hfrecon.sim.targets.NAMED_TARGETS) or
    "aircraft" for a mesh file; "unknown" when the log has no truth file beside it."""
    from hfrecon.evaluation import runs
    from hfrecon.sim.targets import NAMED_TARGETS

    path = runs.default_truth_path(run)
    if not path.exists():
        return "unknown"
    with np.load(path) as t:
        source = json.loads(str(t["meta"])).get("source_mesh", "")
    return source if source in NAMED_TARGETS else "aircraft"


def capture(runs_dir: Path, out: Path) -> None:
    """Each dive's final gate stream and stored decision, pickled."""
    import torch
    from eval_gate import final_gate_stream

    from hfrecon.evaluation import runs
    from hfrecon.prior import ShapePrior

    torch.set_num_threads(1)
    prior, rows = None, []
    for d in sorted(p for p in runs_dir.iterdir() if p.is_dir()):
        run = runs.load_run(d)
        cfg = runs.run_config(run)
        if prior is None:
            prior = ShapePrior.from_config(cfg.prior)
        pipe, rng = final_gate_stream(run, cfg, prior)
        stored = run.summary["prior_gate"]["final"]
        rows.append(dict(dive=d.name, cloud=pipe.target_cloud.points(), target=pipe.target,
                         rng=rng, stored=stored, shape=source_shape(run)))  # fmt: skip
        print(d.name, stored["weight"], stored.get("draws"), flush=True)
    with open(out, "wb") as f:
        pickle.dump(rows, f, protocol=pickle.HIGHEST_PROTOCOL)


def _side_rows(path: Path) -> list[dict]:
    with open(path, "rb") as f:
        rec = pickle.load(f)
    return [
        dict(dive=f"side-pass run {i + 1}", cloud=g["cloud"], target=g["target"], rng=g["rng"],
             stored=g["out"].as_dict(), shape="aircraft")
        for i, g in enumerate(rec["gate"])
    ]  # fmt: skip


def screen(streams: Path, sets: list[str], side: Path | None, draws: int) -> None:
    """The gate with `sets` on each stream: per-draw scores, the decision, the CPU seconds."""
    import torch

    from hfrecon.config import load_config
    from hfrecon.pipeline_parts import thread_view
    from hfrecon.prior.gate import PriorGate
    from hfrecon.prior.shape_prior import ShapePrior

    with open(streams, "rb") as f:
        rows = pickle.load(f)
    if side is not None:
        rows += _side_rows(side)
    cfg = load_config([ROOT / "pipelines/default.toml"], overrides=sets)
    torch.set_num_threads(max(cfg.prior.threads, 1))
    prior = ShapePrior.from_config(cfg.prior)
    gate = PriorGate.from_config(cfg.prior, prior.card, cfg.detect)
    free = copy.copy(gate)
    free.draws = draws
    print(f"sets: {sets or ['(default)']}")
    print("| dive | draw scores | score @stop (run's, diff) | draws | weight (run's) | CPU s |")
    print("|---|---|---|---|---|---|")
    moved, cpu_total, worst = 0, 0.0, 0.0
    for r in rows:
        p = free.target_points(r["cloud"])
        view = free.flow(thread_view(prior))
        scores = free._draw_scores(view, p, r["target"], copy.deepcopy(r["rng"]), stop=False)
        t0 = time.thread_time()
        d = gate(thread_view(prior), r["cloud"], r["target"], copy.deepcopy(r["rng"]))
        cpu = time.thread_time() - t0
        cpu_total += cpu
        st = r["stored"]
        same_n = st.get("draws") == d.draws
        diff = d.score - st["score"] if same_n else float("nan")
        if same_n:
            worst = max(worst, abs(diff))
        w_same = d.weight == st["weight"]
        moved += not w_same
        print(
            f"| {r['dive']} | {' '.join(f'{s:.3f}' for s in scores)} | {d.score:.4f} "
            f"({st['score']:.4f}, {diff:+.4f}) | {d.draws} ({st.get('draws')}) | "
            f"{d.weight:.3f} ({st['weight']:.3f}{'' if w_same else ' CHANGED'}) | {cpu:.2f} |",
            flush=True,
        )
    print(f"weights moved: {moved} of {len(rows)}; max |score diff| at the run's draws "
          f"{worst:.4f} nats; gate CPU {cpu_total:.2f} s in all")  # fmt: skip


BOXES = "true,yaw2,yaw-2,yaw180,top0.6,top-0.6,cy0.3,cy-0.3,cx0.3,cx-0.3"


def perturbed(target, kind: str):
    """`target` changed by `kind`: "true" (unchanged), "yawD" (heading +D deg about the box's
    own z through its centre), "topD" (the top D m higher, the bottom kept), "cxD" / "cyD" (the
    centre D m along the box's x / y)."""
    from hfrecon.geometry import TargetFrame, make_T, rpy_matrix

    if kind == "true":
        return target
    T, size = target.T_world_target, np.array(target.size, np.float64)
    R, c = T[:3, :3], T[:3, 3].copy()
    for head in ("yaw", "top", "cx", "cy"):
        if kind.startswith(head):
            d = float(kind[len(head) :])
            break
    else:
        raise ValueError(f"unknown box change {kind!r}")
    if head == "yaw":
        R = R @ rpy_matrix((0.0, 0.0, d))
    elif head == "top":
        size[2] += d
        c = c + R[:, 2] * d / 2
    else:
        c = c + R[:, 0 if head == "cx" else 1] * d
    return TargetFrame(make_T(R, c), size)


def point_stats(gate, prior, p, target, rng, draws: int) -> dict:
    """Over `draws` encoder draws: the per-point values (log-likelihood minus the completion's
    level) of the gate's subsample, summarised."""
    from hfrecon.prior.gate import model_log_likelihood, trimmed_mean

    rows = []
    for _ in range(draws):
        z = gate.encode(prior, p, target, rng)
        q = (
            p[np.sort(rng.choice(len(p), gate.points, replace=False))]
            if len(p) > gate.points
            else p
        )
        v = model_log_likelihood(prior, z, q, target) - prior.calibration(z)[0].level
        rows.append(
            (trimmed_mean(v, gate.trim), np.mean(v < 0), np.median(v), np.quantile(v, 0.25))
        )
    a = np.asarray(rows)
    m = [float(v) for v in a.mean(0)]
    return dict(mean=m[0], spread=float(a[:, 0].std()), below=m[1], median=m[2], q25=m[3])


class FixedSeabed:
    """The seabed plane and cut of the gate's fit on a whole captured cloud, applied to any
    crop of it (`boxes --fixed-seabed`: a seabed that does not move with the box)."""

    def __init__(self, gate, cloud: np.ndarray):
        from hfrecon.target_detect.detector import SEABED_FIT_POINTS
        from hfrecon.target_detect.fit import above_plane, fit_seabed

        sb, p = gate.seabed, np.asarray(cloud, np.float64)
        self.plane = None
        if hasattr(sb, "seabed_iterations"):  # the detector's fit (the default)
            fit = p[:: max(1, len(p) // SEABED_FIT_POINTS)]
            try:
                n, d, _ = fit_seabed(
                    fit, threshold=sb.seabed_threshold, iterations=sb.seabed_iterations
                )
            except Exception:  # InputError: no plane, every point is target
                return
            cut = above_plane(p, n, d, min_height=sb.min_height, fallback=sb.seabed_threshold)[1]
            self.plane = (n, d, cut)
        else:  # hfrecon.prior.gate_seabed.GateSeabed
            from hfrecon.prior.gate_seabed import level_plane

            fit = p[:: max(1, len(p) // SEABED_FIT_POINTS)]
            r = level_plane(
                fit, threshold=sb.threshold, iterations=sb.iterations, max_tilt=sb.max_tilt
            )
            if r is not None:
                n, d = r
                cut = sb.cut
                if cut is None:
                    cut = above_plane(p, n, d, min_height=sb.min_height, fallback=sb.threshold)[1]
                self.plane = (n, d, cut)

    def above_seabed(self, points: np.ndarray) -> np.ndarray:
        p = np.asarray(points, np.float64)
        if self.plane is None:
            return np.ones(len(p), bool)
        n, d, cut = self.plane
        return p @ n + d > cut


def boxes(
    streams: Path,
    only: list[str],
    kinds: list[str],
    draws: int,
    out: Path | None,
    sets=(),
    fixed_seabed: bool = False,
) -> None:
    """The default gate (with the `--set` overrides) on each stream under perturbed boxes (the
    module note)."""

    import torch

    from hfrecon.config import load_config
    from hfrecon.prior.gate import PriorGate
    from hfrecon.prior.shape_prior import ShapePrior

    with open(streams, "rb") as f:
        rows = [r for r in pickle.load(f) if not only or r["dive"] in only]
    cfg = load_config([ROOT / "pipelines/default.toml"], overrides=list(sets))
    torch.set_num_threads(max(cfg.prior.threads, 1))
    prior = ShapePrior.from_config(cfg.prior)
    gate = PriorGate.from_config(cfg.prior, prior.card, cfg.detect)
    print(f"sets: {list(sets) or ['(default)']}")
    print(
        "| dive | box | points | weight | score (draws) | mean +- spread | below | median | q25 |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    recs, base = [], gate
    for r in rows:
        if fixed_seabed:
            gate = copy.copy(base)
            gate.seabed = FixedSeabed(base, r["cloud"])
        for kind in kinds:
            t = perturbed(r["target"], kind)
            cloud = r["cloud"][t.inside(r["cloud"], cfg.workspace.margin)]
            d = gate(prior, cloud, t, copy.deepcopy(r["rng"]))
            s = point_stats(
                gate, prior, gate.target_points(cloud), t, copy.deepcopy(r["rng"]), draws
            )
            n = len(gate.target_points(cloud))
            recs.append(dict(dive=r["dive"], box=kind, points=n, decision=d.as_dict(), **s))
            print(f"| {r['dive']} | {kind} | {n} | {d.weight:.2f} | {d.score:.3f} ({d.draws}) | "
                  f"{s['mean']:.3f} +- {s['spread']:.3f} | {s['below']:.3f} | {s['median']:.3f} | "
                  f"{s['q25']:.3f} |", flush=True)  # fmt: skip
    if out is not None:
        out.write_text(json.dumps(recs, indent=1))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("capture")
    c.add_argument("runs_dir", type=Path)
    c.add_argument("--out", type=Path, required=True)
    s = sub.add_parser("screen")
    s.add_argument("streams", type=Path)
    s.add_argument("--set", action="append", default=[], dest="sets")
    s.add_argument("--side", type=Path, default=None)
    s.add_argument("--draws", type=int, default=3)
    b = sub.add_parser("boxes")
    b.add_argument("streams", type=Path)
    b.add_argument("--only", default="", help="comma-separated dive names")
    b.add_argument("--boxes", default=BOXES, help=f"comma-separated box changes ({BOXES})")
    b.add_argument("--draws", type=int, default=3)
    b.add_argument("--json", type=Path, default=None)
    b.add_argument("--set", action="append", default=[], dest="sets")
    b.add_argument(
        "--fixed-seabed",
        action="store_true",
        help="the gate's seabed fitted once per dive on the whole captured cloud",
    )
    a = ap.parse_args()
    if a.cmd == "capture":
        capture(a.runs_dir, a.out)
    elif a.cmd == "boxes":
        only = [v for v in a.only.split(",") if v]
        boxes(a.streams, only, a.boxes.split(","), a.draws, a.json, a.sets, a.fixed_seabed)
    else:
        screen(a.streams, a.sets, a.side, a.draws)


if __name__ == "__main__":
    main()
