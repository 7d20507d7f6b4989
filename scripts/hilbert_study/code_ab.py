#!/usr/bin/env python3
"""The default map's update with this tree's code against another commit's, in one process
(issue 18, thirteenth pass): the builds alternate, the fastest process CPU of `--repeat` each is
kept (a shared machine), the map's state arrays (weights, precisions, anchor cells, the hit
support's and the seabed's tallies) compared by sha256; with `--parts`, each build's CPU split
by the update's parts as `update_cost.py --parts` splits it.

The other code is an import-renamed copy of the package (`hfrecon_base`), made once:

    git archive BASE hfrecon | tar -x -C /tmp/ab && mv /tmp/ab/hfrecon /tmp/ab/hfrecon_base
    grep -rl hfrecon /tmp/ab | xargs sed -i -E 's/\\bhfrecon\\./hfrecon_base./g'
    PYTHONPATH=$PWD:/tmp/ab python3 scripts/hilbert_study/code_ab.py LOG... [--repeat 3] [--parts]
"""

from __future__ import annotations

import argparse
import hashlib
import importlib
import sys
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench_hilbert import log_frames  # noqa: E402

from hfrecon.config import load_config  # noqa: E402
from hfrecon.mapping import HilbertMap  # noqa: E402
from hfrecon.mapping import hilbert as H  # noqa: E402
from hfrecon.mapping import hit_support as HS  # noqa: E402
from hfrecon.mapping import seabed_free as SF  # noqa: E402

# the other code (a path on PYTHONPATH, not a dependency: imported by name)
base_config = importlib.import_module("hfrecon_base.config").load_config
BH = importlib.import_module("hfrecon_base.mapping.hilbert")
BHS = importlib.import_module("hfrecon_base.mapping.hit_support")
BSF = importlib.import_module("hfrecon_base.mapping.seabed_free")
BaseMap = BH.HilbertMap
SPENT: dict[str, dict[str, float]] = {"base": defaultdict(float), "new": defaultdict(float)}


def _clock() -> None:
    """Wrap each part's method of both codes so that its process CPU adds up in SPENT."""
    for kind, (h, hs, sf) in (("new", (H, HS, SF)), ("base", (BH, BHS, BSF))):
        parts = {
            "free samples": (h.HilbertMap, "_free_samples"),
            "hit support": (hs.HitSupport, "scale"),
            "seabed observe": (sf.SeabedFree, "observe"),
            "seabed samples": (sf.SeabedFree, "samples"),
            "insert": (h.HilbertMap, "_insert"),
            "learn": (h.HilbertMap, "_learn"),
        }
        for name, (cls, attr) in parts.items():
            f = getattr(cls, attr)

            def timed(*a, _f=f, _n=name, _k=kind, **k):
                t = time.process_time()
                try:
                    return _f(*a, **k)
                finally:
                    SPENT[_k][_n] += time.process_time() - t

            setattr(cls, attr, timed)


def _digest(hm) -> dict[str, str]:
    n = hm.num_anchors
    st = {"weights": hm._w[:n], "precision": hm._prec[:n], "anchor_cells": hm._store.cells[:n]}
    st |= hm._support.state() | hm._seabed.state()
    return {
        k: hashlib.sha256(np.ascontiguousarray(v).tobytes()).hexdigest()[:12] for k, v in st.items()
    }


def _build(kind: str, frames) -> tuple[float, object]:
    cfg = base_config() if kind == "base" else load_config()
    hm = (BaseMap if kind == "base" else HilbertMap).from_config(cfg.hilbert, seed=cfg.seed)
    t0 = time.process_time()
    for o, p in frames:
        hm.update(o, p)
    return time.process_time() - t0, hm


def main() -> None:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("logs", nargs="+", type=Path)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--parts", action="store_true")
    a = ap.parse_args()
    if a.parts:
        _clock()
    for log in a.logs:
        frames = log_frames(load_config(), log)[0]
        for kind in ("base", "new"):  # the kernels compiled before any timing
            _build(kind, frames[:30])
        best: dict[str, float] = {}
        dig: dict[str, dict[str, str]] = {}
        split: dict[str, dict[str, float]] = {}
        for r in range(a.repeat):
            for kind in ("base", "new") if r % 2 == 0 else ("new", "base"):
                SPENT[kind].clear()
                t, hm = _build(kind, frames)
                if t < best.get(kind, float("inf")):
                    best[kind], split[kind] = t, dict(SPENT[kind])
                dig[kind] = _digest(hm)
        n = len(frames)
        for k in ("base", "new"):
            print(f"  {k}: {1000 * best[k] / n:.3f} ms/frame (cpu, best of {a.repeat})  {dig[k]}")
        if a.parts:
            for name in [*split["base"], "rest"]:
                v = [split[k].get(name, best[k] - sum(split[k].values())) for k in ("base", "new")]
                print(f"    {name:15s} base {1000 * v[0] / n:6.3f}  new {1000 * v[1] / n:6.3f} "
                      f"ms/frame  x{v[1] / v[0]:.2f}")  # fmt: skip
        same = dig["new"] == dig["base"]
        print(
            f"{log.name}: new/base x{best['new'] / best['base']:.3f}; same bits: {same}", flush=True
        )


if __name__ == "__main__":
    main()
