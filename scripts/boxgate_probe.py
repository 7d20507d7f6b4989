"""Issue 17 (boxgate): the prior's gate under a rough box, end to end.

    python3 scripts/boxgate_probe.py campaign --logs work/suite-dev --dives a,b,... \
        [--boxes cy0.3,cy-0.3,...] [--set KEY=VALUE ...] --out work/bg/probe.toml
    python3 scripts/boxgate_probe.py table RUNS_DIR [RUNS_DIR_B] [--base BASE_RUNS]

`campaign` writes a campaign for `hfrecon batch` with one run per dive x moved box: each run's
`set` moves the dive's own target preset (`<stem>.target.toml` beside its log) by
`screen_gate.perturbed` (`cyD` / `cxD`: the centre D m along the box's y / x, `yawD`: the heading
D deg about the box's z, `topD`: the top D m higher, the bottom kept), named `<stem>+<box>`. The
true boxes are the baseline run's (r42). `decide` replays each captured gate stream
(`screen_gate.py capture` of the runs: the cloud, box and generator the run's gate received)
through the default gate and the gate with `--set` (and `--card`'s range); `instrument` puts the
default's runs beside a candidate's weights (`decide --json`) and its runs where they differ.
`table` prints per run the gate's final decision
(summary.json: weight, score, draws) and the evaluation's surface F, cell F and hits + mirror
F; with a second folder, the two side by side (the weight / F of B and B - A); `--base` adds the
dive's true-box row from that folder.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import tomllib

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scripts"))

BOXES = "cy0.3,cy-0.3,cx0.3,cx-0.3,yaw3,yaw-3,top0.3,top-0.3"
COMMON = ["output.rerun=false", "output.mcap=false", "output.every=1000000"]


def _fmt(v) -> str:
    return "[" + ", ".join(f"{float(x):.6f}" for x in v) + "]"


def moved_sets(target_toml: Path, kind: str) -> list[str]:
    """The `set` lines that put the dive's box at `kind` (screen_gate.perturbed)."""
    from scipy.spatial.transform import Rotation
    from screen_gate import perturbed

    from hfrecon.geometry import TargetFrame, make_T, rpy_matrix

    t = tomllib.loads(target_toml.read_text())["target"]
    frame = TargetFrame(make_T(rpy_matrix(t["rpy_deg"]), t["center"]), np.asarray(t["size"]))
    m = perturbed(frame, kind)
    R, c = m.T_world_target[:3, :3], m.T_world_target[:3, 3]
    rpy = Rotation.from_matrix(R).as_euler("xyz", degrees=True)
    return [
        f"target.center={_fmt(c)}",
        f"target.rpy_deg={_fmt(rpy)}",
        f"target.size={_fmt(m.size)}",
    ]


def campaign(
    logs: Path, dives: list[str], kinds: list[str], sets: list[str], out: Path, only=()
) -> None:
    """The moved-box campaign file (module note); `only`: just these run names."""
    lines = [
        "# issue 17 (boxgate): moved boxes, made by scripts/boxgate_probe.py campaign",
        "[campaign]",
        f'logs = "{logs.resolve()}"',
        f'pipelines = ["{(ROOT / "pipelines/default.toml").resolve()}"]',
        "set = " + json.dumps(COMMON + sets),
        "octomap = false",
        "plots = false",
        "",
    ]
    runs = [(d, k) for d in dives for k in kinds if not only or f"{d}+{k}" in only]
    for d, kind in runs:
        lines += [
            "[[run]]",
            f'log = "{d}.mcap"',
            f'name = "{d}+{kind}"',
            "set = " + json.dumps(moved_sets(logs / f"{d}.target.toml", kind)),
            "",
        ]
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(lines))
    print(f"{out}: {len(runs)} runs")


def row(run_dir: Path) -> dict | None:
    """The gate's final decision and the F numbers of one run folder (None: not finished)."""
    found = sorted(run_dir.glob("*.summary.json"))  # named after the log, not the run
    if not found:
        return None
    s = found[0]
    e = s.with_name(s.name.replace(".summary.json", ".eval.json"))
    if not e.exists():
        return None
    g = json.loads(s.read_text())["prior_gate"]["final"]
    m = json.loads(e.read_text())["methods"]
    return dict(
        weight=float(g["weight"]),
        score=g.get("score"),
        draws=g.get("draws"),
        f=m["fused"]["surface"]["fscore"],
        cell=m["fused"]["cell"]["fscore"],
        hm=m["hits_mirror"]["surface"]["fscore"],
        extra=g.get("box_scores"),
    )


def table(a: Path, b: Path | None, base: Path | None) -> None:
    """Per run: weight, score, F, cell F, hits + mirror (module note)."""
    names = sorted(p.name for p in a.iterdir() if p.is_dir())
    head = "| run | weight | score | F | cell F | hits + mirror |"
    if b is not None:
        head += " weight B | score B | F B | F B - A | cell F B - A |"
    print(head)
    print("|" + "---|" * (head.count("|") - 1))
    if base is not None:
        for d in sorted({n.split("+")[0] for n in names}):
            r = row(base / d)
            if r is not None:
                print(f"| {d} (true, base) | {r['weight']:.2f} | {r['score']:.3f} | "
                      f"{r['f']:.4f} | {r['cell']:.4f} | {r['hm']:.4f} |")  # fmt: skip
    fa, fb = [], []
    for n in names:
        r = row(a / n)
        if r is None:
            continue
        sc = f"{r['score']:.3f}" if r["score"] is not None else "-"
        line = (
            f"| {n} | {r['weight']:.2f} | {sc} | {r['f']:.4f} | {r['cell']:.4f} | {r['hm']:.4f} |"
        )
        if b is not None:
            q = row(b / n)
            if q is None:
                continue
            fa.append(r["f"])
            fb.append(q["f"])
            sq = f"{q['score']:.3f}" if q["score"] is not None else "-"
            line += (f" {q['weight']:.2f} | {sq} | {q['f']:.4f} | {q['f'] - r['f']:+.4f} | "
                     f"{q['cell'] - r['cell']:+.4f} |")  # fmt: skip
        print(line)
    if fa:
        print(f"\nmean F over {len(fa)}: A {np.mean(fa):.4f}, B {np.mean(fb):.4f}")


def decide(streams: list[Path], sets: list[str], card: Path | None, out: Path | None) -> None:
    """Per captured gate stream (`screen_gate.py capture` of a run folder: what the run's gate
    received): the default gate's decision and the gate's with `sets` (and `card`'s range)."""
    import copy
    import pickle

    import torch

    from hfrecon.config import load_config
    from hfrecon.prior.checkpoint import load_prior_weights
    from hfrecon.prior.gate import PriorGate, gate_range
    from hfrecon.prior.shape_prior import ShapePrior

    torch.set_num_threads(1)
    base_cfg = load_config([ROOT / "pipelines/default.toml"])
    cfg = load_config([ROOT / "pipelines/default.toml"], overrides=sets)
    prior = ShapePrior.from_config(base_cfg.prior)
    base = PriorGate.from_config(base_cfg.prior, prior.card, base_cfg.detect)
    cand = PriorGate.from_config(cfg.prior, prior.card, cfg.detect)
    if card is not None:
        p = cfg.prior
        cand.range = gate_range(
            load_prior_weights(card)["card"]["gate"],
            full_quantile=p.gate_full_quantile,
            zero_quantile=p.gate_zero_quantile,
            zero_margin=p.gate_zero_margin,
        )
    assert base.range is not None and cand.range is not None
    print(f"sets {sets}; range {cand.range.zero:.3f} .. {cand.range.full:.3f} "
          f"(default {base.range.zero:.3f} .. {base.range.full:.3f})")  # fmt: skip
    print(
        "| run | weight (stored) | default: weight, score | candidate: weight, score | box scores |"
    )
    print("|---|---|---|---|---|")
    recs = []
    for path in streams:
        with open(path, "rb") as f:
            rows = pickle.load(f)
        for r in rows:
            d0 = base(prior, r["cloud"], r["target"], copy.deepcopy(r["rng"]))
            d1 = cand(prior, r["cloud"], r["target"], copy.deepcopy(r["rng"]))
            bs = " ".join(f"{k}:{v:.2f}" for k, v in (d1.box_scores or {}).items())
            flag = "" if d0.weight == d1.weight else " CHANGED"
            print(f"| {r['dive']} | {r['stored']['weight']:.2f} | {d0.weight:.2f} {d0.score:.3f} | "
                  f"{d1.weight:.2f} {d1.score:.3f} | {bs} |{flag}", flush=True)  # fmt: skip
            recs.append(dict(dive=r["dive"], w0=d0.weight, s0=d0.score, w1=d1.weight, s1=d1.score,
                             boxes=d1.box_scores))  # fmt: skip
    if out is not None:
        out.write_text(json.dumps(recs, indent=1))


def instrument(a: Path, b: Path, decisions: list[Path]) -> None:
    """The default's runs `a` against a candidate: its weight per run from `decide`'s json, its
    run in `b` where that weight differs (elsewhere the fused grid is `a`'s)."""
    dec = {r["dive"]: r for p in decisions for r in json.loads(p.read_text())}
    print("| run | weight | score | F | cell F | hits + mirror | weight B | score B | F B | "
          "F B - A | cell F B - A |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    groups: dict[bool, list] = {False: [], True: []}
    for d in sorted(p for p in a.iterdir() if p.is_dir()):
        r, q = row(d), dec.get(d.name)
        if r is None or q is None:
            continue
        changed = q["w1"] != r["weight"]
        rb = row(b / d.name) if changed else r
        if rb is None:
            print(f"| {d.name} | pending |")
            continue
        air = not d.name.startswith(("ship", "box"))
        groups[air].append((rb["f"] - r["f"], rb["cell"] - r["cell"], changed, r["f"], rb["f"]))
        print(f"| {d.name} | {r['weight']:.2f} | {r['score']:.3f} | {r['f']:.4f} | {r['cell']:.4f} "
              f"| {r['hm']:.4f} | {q['w1']:.2f} | {q['s1']:.3f} | {rb['f']:.4f} | "
              f"{rb['f'] - r['f']:+.4f} | {rb['cell'] - r['cell']:+.4f} |")  # fmt: skip
    # runs `decide` replayed but `a` does not hold, with the default's weight: B - A is 0 there
    # (the weight is the only gate output the fusion reads), so `a` may hold the changed runs only
    held = {d.name for d in a.iterdir() if d.is_dir()}
    same = [n for n, q in dec.items() if n not in held and q["w1"] == q["w0"]]
    for air, g in groups.items():
        if g:
            v = np.asarray(g, float)
            print(f"\n{'aircraft' if air else 'non-aircraft'}: {len(g)} runs, {int(v[:, 2].sum())} "
                  f"weights changed; mean F {v[:, 3].mean():.4f} -> {v[:, 4].mean():.4f} "
                  f"({v[:, 0].mean():+.4f}), worst {v[:, 0].min():+.4f}, "
                  f"best {v[:, 0].max():+.4f}; mean cell F {v[:, 1].mean():+.4f}")  # fmt: skip
            k = sum(1 for n in same if (not n.startswith(("ship", "box"))) == air)
            if k:
                print(f"  with the {k} unchanged runs not in {a.name} (B - A = 0): mean F "
                      f"{v[:, 0].sum() / (len(g) + k):+.4f}, cell F "
                      f"{v[:, 1].sum() / (len(g) + k):+.4f} over {len(g) + k}")  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("campaign")
    c.add_argument("--logs", type=Path, default=ROOT / "work/suite-dev")
    c.add_argument("--dives", required=True, help="comma-separated log stems")
    c.add_argument("--boxes", default=BOXES)
    c.add_argument("--set", action="append", default=[], dest="sets")
    c.add_argument("--out", type=Path, required=True)
    c.add_argument("--only", default="", help="comma-separated run names (<stem>+<box>) to keep")
    t = sub.add_parser("table")
    t.add_argument("runs", type=Path)
    t.add_argument("runs_b", type=Path, nargs="?", default=None)
    t.add_argument("--base", type=Path, default=None)
    d = sub.add_parser("decide")
    d.add_argument("streams", type=Path, nargs="+")
    d.add_argument("--set", action="append", default=[], dest="sets")
    d.add_argument("--card", type=Path, default=None, help="weights file whose gate card to use")
    d.add_argument("--json", type=Path, default=None)
    i = sub.add_parser("instrument")
    i.add_argument("runs", type=Path)
    i.add_argument("runs_b", type=Path)
    i.add_argument("decisions", type=Path, nargs="+")
    a = ap.parse_args()
    if a.cmd == "decide":
        decide(a.streams, a.sets, a.card, a.json)
    elif a.cmd == "instrument":
        instrument(a.runs, a.runs_b, a.decisions)
    elif a.cmd == "campaign":
        only = [v for v in a.only.split(",") if v]
        campaign(a.logs, a.dives.split(","), a.boxes.split(","), a.sets, a.out, only)
    else:
        table(a.runs, a.runs_b, a.base)


if __name__ == "__main__":
    main()
