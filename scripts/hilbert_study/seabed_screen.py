#!/usr/bin/env python3
"""Screening tools of the seabed-aware free space (issue 16, eighth pass; hilbert.seabed_free_*).

seabed_screen.py campaign OUT.toml DIVE[,DIVE...]|all [key=value ...]
    a copy of /work/main/work/suite-now.toml with this tree's pipelines/default.toml, only
    those dives (in that order) and the --set values added to its `set`
seabed_screen.py table BASE_RUNS RUNS
    per dive: hit counts F / ROC-AUC, Hilbert-only F / AUC base -> other, the floor
    (Hilbert-only >= counts on both), the fused F, cell F, AUC, unseen recall, and the
    hilbert_update stage seconds (wall) of both runs
seabed_screen.py mirror RUNS[,RUNS...] DIVE [DIVE ...]
    the mirror's seabed estimate (`mirror.seabed_height`) on each run's Hilbert grid, read
    untempered (T = 4)
seabed_screen.py fp RUNS DIVE
    the Hilbert-only mesh (level 0.6, the target mask) split by height: its vertices more
    than 0.3 m from the true target, not dropped as seabed (evaluate's rule)
"""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
SUITE = Path("/work/main/work/suite-now.toml")


def campaign(out: str, dives: str, sets: list[str]) -> None:
    head, *runs = re.split(r"(?m)^\[\[run\]\]\n", SUITE.read_text())
    name = {r: re.search(r'log = "([^"]+)\.mcap"', r).group(1) for r in runs}  # type: ignore[union-attr]
    order = [n for n in dives.split(",")] if dives != "all" else list(name.values())
    head = re.sub(r'"[^"]*/pipelines/default\.toml"', f'"{ROOT}/pipelines/default.toml"', head)
    m = re.search(r"(?m)^set = \[(.*)\]$", head)
    old = m.group(1) if m else ""
    new = ", ".join([old] + [json.dumps(s) for s in sets]) if sets else old
    head = re.sub(r"(?m)^set = .*$", lambda _: f"set = [{new}]", head)
    keep = sorted((r for r in runs if name[r] in order), key=lambda r: order.index(name[r]))
    Path(out).write_text(head + "".join("[[run]]\n" + r for r in keep))
    print(f"{out}: {len(keep)} runs")


def _methods(d: Path, n: str) -> dict | None:
    p = d / n / f"{n}.eval.json"
    return json.loads(p.read_text())["methods"] if p.exists() else None


def _update_s(d: Path, n: str) -> float:
    p = d / n / f"{n}.summary.json"
    return json.loads(p.read_text())["timings_s"]["hilbert_update"] if p.exists() else np.nan


def table(base: Path, other: Path) -> None:
    def f(m, k):
        return m[k]["surface"]["fscore"]

    def a(m, k):
        return m[k]["occupancy"]["roc_auc"]

    def ok(m):
        hc = f(m, "hilbert") >= f(m, "hit_counts") and a(m, "hilbert") >= a(m, "hit_counts")
        return "yes" if hc else "NO"

    print("| dive | counts F / AUC | Hilbert-only F / AUC base -> other | floor | fused F | "
          "fused cell F | fused AUC | fused unseen recall | hilbert_update s |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|---|")
    for p in sorted(other.glob("*/*.eval.json")):
        n = p.parent.name
        mb, mo = _methods(base, n), _methods(other, n)
        if mb is None or mo is None:
            continue
        fu = [
            f"{g(mb):.4f} / {g(mo):.4f}"
            for g in (
                lambda m: f(m, "fused"),
                lambda m: m["fused"]["cell"]["fscore"],
                lambda m: a(m, "fused"),
                lambda m: m["fused"]["surface"]["unseen"]["recall"],
            )
        ]
        print(f"| {n} | {f(mb, 'hit_counts'):.3f} / {a(mb, 'hit_counts'):.3f} | "
              f"{f(mb, 'hilbert'):.3f} / {a(mb, 'hilbert'):.3f} -> {f(mo, 'hilbert'):.3f} / "
              f"{a(mo, 'hilbert'):.3f} | {ok(mb)} / {ok(mo)} | " + " | ".join(fu)
              + f" | {_update_s(base, n):.2f} / {_update_s(other, n):.2f} |")  # fmt: skip


def _run(d: Path):
    from hfrecon.evaluation import runs

    return runs.load_run(d)


def _untempered(h: np.ndarray, T: float = 4.0) -> np.ndarray:
    q = np.clip(h.astype(np.float64), 1e-7, 1 - 1e-7)
    u = 1.0 / (1.0 + np.exp(-T * np.log(q / (1 - q))))
    u[h == 0.5] = 0.5
    return u


def mirror_seabed(runs_dirs: str, dives: list[str]) -> None:
    sys.path.insert(0, str(Path(__file__).parent))
    from seabed import _Grid

    from hfrecon import mirror
    from hfrecon.geometry import TargetFrame

    for d in dives:
        for r in runs_dirs.split(","):
            run = _run(Path(r) / d)
            size = np.load(Path(r) / d / f"{d}.fused.npz")["target_size"]
            target = TargetFrame(np.asarray(run.T_world_target, float), np.asarray(size, float))
            g = _Grid(run.spec, _untempered(run.grids["hilbert"]))
            print(d, r, "mirror seabed estimate", mirror.seabed_height(g, target, 0.1))


def fp(runs_dir: Path, dive: str) -> None:
    from skimage.measure import marching_cubes

    from hfrecon.evaluation import runs
    from hfrecon.evaluation.metrics import MeshDistance
    from hfrecon.truth import Truth

    run = _run(runs_dir / dive)
    truth = Truth.load(runs.default_truth_path(run))
    v = marching_cubes(np.where(run.target_mask, run.grids["hilbert"], 0.0), 0.6)[0]
    pts = run.spec.origin + (v + 0.5) * run.spec.resolution
    dt, ds = MeshDistance(truth.target)(pts), MeshDistance(truth.seabed)(pts)
    kept = ~((ds <= 0.3) & (ds < dt))
    far = kept & (dt > 0.3)
    print(f"vertices {len(pts)}, kept {kept.sum()}, within 0.3 m of the target "
          f"{(dt[kept] <= 0.3).mean():.3f}, false {far.sum()}")  # fmt: skip
    for lo, hi in ((-9, 0), (0, 0.3), (0.3, 0.6), (0.6, 1.0), (1.0, 99)):
        m = far & (pts[:, 2] >= lo) & (pts[:, 2] < hi)
        med = np.median(ds[m]) if m.any() else np.nan
        print(f"  z in [{lo}, {hi}) m: {m.sum()} false vertices, median to the seabed {med:.2f} m")


def main(argv: list[str]) -> None:
    if len(argv) < 3:
        raise SystemExit(__doc__)
    cmd, rest = argv[0], argv[1:]
    if cmd == "campaign":
        campaign(rest[0], rest[1], rest[2:])
    elif cmd == "table":
        table(Path(rest[0]), Path(rest[1]))
    elif cmd == "mirror":
        mirror_seabed(rest[0], rest[1:])
    elif cmd == "fp":
        fp(Path(rest[0]), rest[1])
    else:
        raise SystemExit(__doc__)


if __name__ == "__main__":
    main(sys.argv[1:])
