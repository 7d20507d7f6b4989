"""Issue 16/18 (ninth pass): the blind step's CPU seconds and its cells, setting by setting, in
one process on the same inputs (A B A B: the ratios hold while the machine's load moves).

Runs the pipeline once per dive with the blind preset, keeps the final result's inputs of
`fusion_blind.lifted`, then re-runs `lifted` on them with each variant (KEY=VALUE,... of the
`BlindPrior` fields: samples, band, coarse_min, floor, min_p, ridge_sigma, stride, solver,
sample_solver) and prints its thread CPU seconds (best of --repeat), cells read, cells lifted
and how many of the first variant's lifted cells it also lifts.

    PYTHONPATH=$PWD python3 -m scripts.fusion_study.blind_step_cost c182-stbd-near \
        --variants "" samples=8192,coarse_min=0.85"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
import time
from pathlib import Path

import numpy as np

from .blind_sequence import run_one


def _parse(spec: str, base):
    kw = {}
    for item in filter(None, spec.split(",")):
        k, _, v = item.partition("=")
        f = type(getattr(base, k))
        kw[k] = v if f is str else f(v)
    return dataclasses.replace(base, **kw)


def main() -> None:
    from hfrecon import fusion_blind

    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("dives", nargs="+")
    ap.add_argument("--variants", nargs="+", default=[""])
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--preset", default="blind-prior@output.threads=false")
    args = ap.parse_args()
    orig = fusion_blind.lifted
    for dive in args.dives:
        got: dict = {}

        def spy(pipe, fused, grids, spec, t, got=got):
            got.update(pipe=pipe, fused=fused, grids=grids, spec=spec, t=t)
            return orig(pipe, fused, grids, spec, t)

        fusion_blind.lifted = spy
        try:
            with tempfile.TemporaryDirectory() as tmp:
                run_one(dive, args.preset, Path(tmp))
        finally:
            fusion_blind.lifted = orig
        if not got or got["pipe"].prior_state is None or got["pipe"].prior_state.weight <= 0:
            print(f"{dive}: the blind step does not run")
            continue
        pipe, fused = got["pipe"], np.asarray(got["fused"], np.float32)
        base_sched, first = pipe.schedule, None
        results = {v: [] for v in args.variants}
        for _ in range(args.repeat):
            for v in args.variants:
                pipe.schedule = dataclasses.replace(base_sched, blind=_parse(v, base_sched.blind))
                cpu = time.thread_time()
                out = orig(pipe, got["fused"], got["grids"], got["spec"], got["t"])
                sec = time.thread_time() - cpu
                raised = np.asarray(out, np.float32) != fused
                results[v].append((sec, int(pipe.counts.get("blind_cells", 0)), raised))
        pipe.schedule = base_sched
        for v in args.variants:
            sec = min(r[0] for r in results[v])
            cells, raised = results[v][-1][1], results[v][-1][2]
            if first is None:
                first = raised
            both = int(np.count_nonzero(raised & first))
            n, m = int(raised.sum()), int(first.sum())
            print(f"{dive:22s} {v or '(preset)':40s} CPU {sec:5.2f} s  cells {cells:6d}  lifted "
                  f"{n:5d}  of the first's {both}/{m}", flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
