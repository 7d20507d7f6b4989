"""The prior's completion against the sonar's free space, per dive and perturbed box (issue 17).

    nice python3 scripts/screen_free.py capture RUNS_DIR --out work/fg/free.pkl [--pad 2]
    nice python3 scripts/screen_free.py table work/gate17/streams.pkl work/fg/free.pkl
        [--boxes-json work/gate17/boxes.json] [--boxes true,cy0.3,...] [--only a,b]
        [--draws 1] [--json OUT]
    python3 scripts/screen_free.py summary OUT

`capture` replays each dive's log (the run's config, the pipeline's crop: range limits and the
workspace) into a `hfrecon.prior.gate_free.FreeSpace` over the run's box plus `--pad` m: per
cell the rays that crossed it without a return (the pass tally's tracing, `free_pass_stop`
short of the hit) and the hits. The lattice is the world's, so one capture serves every
perturbed box. `table` encodes each captured gate stream (`screen_gate.py capture`) under each
box change (`screen_gate.perturbed`, the cloud cropped to that box, the gate's seabed cut, the
gate's encoder draw from the stream's generator) and prints the share of the prior's
completion (its 512 calibration samples, to world with that box) in free cells, at several
(min passes, margin cells) settings, next to the gate's weight and score under the same box
(from `screen_gate.py boxes --json`, when given).
"""

from __future__ import annotations

import argparse
import copy
import json
import pickle
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scripts"))

# (min passes, margin cells)
SETTINGS = ((1.0, 1), (3.0, 1), (3.0, 2), (10.0, 2), (3.0, 5), (10.0, 5), (10.0, 10))


def capture(runs_dir: Path, out: Path, pad: float, only: list[str]) -> None:
    """Each dive's FreeSpace from its log, pickled as {dive: FreeSpace}."""
    from hfrecon.evaluation import runs
    from hfrecon.io.mcap_source import FrameSource
    from hfrecon.pipeline import ReconPipeline
    from hfrecon.prior.gate_free import FreeSpace

    rec = {}
    for d in sorted(p for p in runs_dir.iterdir() if p.is_dir()):
        if only and d.name not in only:
            continue
        run = runs.load_run(d)
        cfg = runs.run_config(run)
        pipe = ReconPipeline.from_config(cfg, prior=None)
        fs = FreeSpace.around(pipe.target, pad=pad, resolution=cfg.workspace.resolution,
                              stop=cfg.fusion.free_pass_stop)  # fmt: skip
        assert run.log_path is not None
        for frame in FrameSource.from_config(run.log_path, cfg.input):
            pts, _ = pipe._crop(frame)
            pipe.workspace.observe(pts)
            fs.add(frame.origin_world, pts)
        rec[d.name] = fs
        print(d.name, fs.passes.shape, int((fs.passes >= 3).sum()), int(fs.hits.sum()), flush=True)
    with open(out, "wb") as f:
        pickle.dump(rec, f, protocol=pickle.HIGHEST_PROTOCOL)


def table(streams: Path, free: Path, kinds: list[str], only: list[str], draws: int,
          boxes_json: Path | None, out: Path | None) -> None:  # fmt: skip
    """Free shares of the completion per dive x box (module note)."""
    import torch
    from screen_gate import perturbed

    from hfrecon.config import load_config
    from hfrecon.prior.gate import PriorGate
    from hfrecon.prior.gate_free import completion_world
    from hfrecon.prior.shape_prior import ShapePrior

    with open(streams, "rb") as f:
        rows = [r for r in pickle.load(f) if not only or r["dive"] in only]
    with open(free, "rb") as f:
        spaces = pickle.load(f)
    known = {}
    if boxes_json is not None:
        known = {(r["dive"], r["box"]): r for r in json.loads(boxes_json.read_text())}
    cfg = load_config([ROOT / "pipelines/default.toml"])
    torch.set_num_threads(max(cfg.prior.threads, 1))
    prior = ShapePrior.from_config(cfg.prior)
    gate = PriorGate.from_config(cfg.prior, prior.card, cfg.detect)
    from hfrecon.mirror import mirror_points, reflection

    sym = (cfg.target.symmetry_normal, cfg.target.symmetry_offset)
    heads = " | ".join(f"free p>={p:g} m{m}" for p, m in SETTINGS)
    print(f"| dive | box | weight | score | {heads} | near m1 | mirrored p>=1 m1 | "
          "free / (free + near) |")  # fmt: skip
    print("|---|---|---|---|" + "---|" * (len(SETTINGS) + 3))
    recs = []
    for r in rows:
        fs = spaces[r["dive"]]
        masks = [fs.free_mask(min_passes=p, margin=m) for p, m in SETTINGS] + [fs.near_mask(1)]
        for kind in kinds:
            t = perturbed(r["target"], kind)
            cloud = r["cloud"][t.inside(r["cloud"], cfg.workspace.margin)]
            p = gate.target_points(cloud)
            rng = copy.deepcopy(r["rng"])
            shares = np.zeros((draws, len(masks) + 1))
            for i in range(draws):
                z = gate.encode(prior, p, t, rng)
                c = completion_world(prior, z, t)
                cm = mirror_points(reflection(t, *sym), c)  # the completion's mirror image
                shares[i, :-1] = [fs.free_share(c, mask=mk) for mk in masks]
                shares[i, -1] = fs.free_share(cm, mask=masks[0])
            k = known.get((r["dive"], kind), {}).get("decision", {})
            w, s = k.get("weight", float("nan")), k.get("score", float("nan"))
            sh = shares.mean(0)
            ratio = sh[1] / max(sh[1] + sh[-2], 1e-9)  # among the completion's observed cells
            recs.append(dict(dive=r["dive"], box=kind, weight=w, score=s, shape=_shape(r),
                             shares=sh.tolist(), ratio=ratio))  # fmt: skip
            cols = " | ".join(f"{v:.3f}" for v in sh)
            line = f"| {r['dive']} | {kind} | {w:.2f} | {s:.3f} | {cols} | {ratio:.3f} |"
            print(line, flush=True)
    if out is not None:
        out.write_text(json.dumps(dict(settings=SETTINGS, rows=recs), indent=1))


def _shape(row: dict) -> str:
    """The dive's simulated target as `screen_gate.py capture` recorded it; a capture made before
    it recorded shapes is told by the suite's name prefixes (ship-, box-: suite-dev's only)."""
    if "shape" in row:
        return row["shape"]
    prefix = {"ship-": "ship-hull", "box-": "box-structure"}
    return next((s for p, s in prefix.items() if row["dive"].startswith(p)), "aircraft")


def summary(path: Path) -> None:
    """Per setting: the range of the free share on the aircraft (at the true box and over every
    box change) and on each non-aircraft shape (every box change), and whether a threshold puts
    all non-aircraft cases on one side of all aircraft."""
    rec = json.loads(path.read_text())
    rows, settings = rec["rows"], [tuple(s) for s in rec["settings"]]
    names = [f"free p>={p:g} m{m}" for p, m in settings] + ["near m1"]
    names += ["mirrored p>=1 m1"] if len(rows[0]["shares"]) > len(names) else []
    names += ["free / (free + near)"]
    shapes = sorted({_shape(r) for r in rows} - {"aircraft"})
    print(
        "| statistic | aircraft (true box) | aircraft (all boxes) | "
        + " | ".join(f"{s} (all boxes)" for s in shapes)
        + " | others vs aircraft |"
    )
    print("|---|---|---|" + "---|" * (len(shapes) + 1))
    for i, name in enumerate(names):
        val = [r["shares"][i] if i < len(r["shares"]) else r["ratio"] for r in rows]
        by: dict[str, list[float]] = {}
        for v, r in zip(val, rows, strict=True):
            by.setdefault(_shape(r), []).append(v)
        true = [v for v, r in zip(val, rows, strict=True)
                if _shape(r) == "aircraft" and r["box"] == "true"]  # fmt: skip
        a, o = by.get("aircraft", []), [v for s in shapes for v in by[s]]
        if not a or not o:
            sep = "-"
        else:
            sep = ("others above" if min(o) > max(a) else "others below" if max(o) < min(a)
                   else f"overlap ({sum(min(o) <= v <= max(o) for v in a)} aircraft cases in "
                   "the others' range)")  # fmt: skip
        span = [f"{min(by[s]):.3f} .. {max(by[s]):.3f}" for s in shapes]
        rng = [f"{min(x):.3f} .. {max(x):.3f}" if x else "-" for x in (true, a)]
        print(f"| {name} | " + " | ".join(rng + span) + f" | {sep} |")


def main() -> None:
    from screen_gate import BOXES

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("capture")
    c.add_argument("runs_dir", type=Path)
    c.add_argument("--out", type=Path, required=True)
    c.add_argument("--pad", type=float, default=2.0)
    c.add_argument("--only", default="")
    t = sub.add_parser("table")
    t.add_argument("streams", type=Path)
    t.add_argument("free", type=Path)
    t.add_argument("--boxes-json", type=Path, default=None)
    t.add_argument("--boxes", default=BOXES)
    t.add_argument("--only", default="")
    t.add_argument("--draws", type=int, default=1)
    t.add_argument("--json", type=Path, default=None)
    m = sub.add_parser("summary")
    m.add_argument("json", type=Path)
    a = ap.parse_args()
    only = [v for v in getattr(a, "only", "").split(",") if v]
    if a.cmd == "capture":
        capture(a.runs_dir, a.out, a.pad, only)
    elif a.cmd == "summary":
        summary(a.json)
    else:
        table(a.streams, a.free, a.boxes.split(","), only, a.draws, a.boxes_json, a.json)


if __name__ == "__main__":
    main()
