"""The prior's exact-trace ODE evaluation (`ODENet.forward_with_trace`) of this tree against the
one of a git revision: the same bits? and CPU ms a call (one torch thread, the shipped prior).

    nice python3 scripts/bench_trace.py                 # against HEAD~1's pointflow.py
    nice python3 scripts/bench_trace.py --ref 1ac2f8a --points 256 512 2048 8192 --repeat 3

Each size is timed old, new, old, new ... (`--repeat` pairs) on the same inputs, in CPU time of
this thread (a shared machine's load hardly moves it); the bit check runs `--trials` random
contexts and point counts (1..9000).
"""

from __future__ import annotations

import argparse
import subprocess
import time
import types
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def reference(ref: str):
    """`ODENet.forward_with_trace` as pointflow.py had it at git revision `ref`."""
    src = subprocess.run(
        ["git", "show", f"{ref}:hfrecon/prior/pointflow.py"],
        cwd=ROOT, capture_output=True, text=True, check=True,
    ).stdout  # fmt: skip
    mod = types.ModuleType("pointflow_ref")
    exec(compile(src, f"{ref}:pointflow.py", "exec"), mod.__dict__)  # noqa: S102 - our own file
    return mod.ODENet.forward_with_trace


def main() -> None:
    import torch

    from hfrecon.config import load_config
    from hfrecon.prior.shape_prior import ShapePrior

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--ref", default="HEAD~1")
    ap.add_argument("--points", type=int, nargs="+", default=[256, 512, 2048, 8192])
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--trials", type=int, default=30)
    args = ap.parse_args()
    torch.set_num_threads(1)
    old = reference(args.ref)
    prior = ShapePrior.from_config(load_config([ROOT / "pipelines/default.toml"]).prior)
    net = prior.model.point_cnf.cnfs()[0].odefunc.diffeq
    gen = torch.Generator().manual_seed(0)
    with torch.no_grad():
        same = 0
        for _ in range(args.trials):
            c = torch.cat([torch.rand(1, generator=gen) * 0.5, torch.randn(128, generator=gen)])
            x = torch.randn(int(torch.randint(1, 9000, (1,), generator=gen)), 3, generator=gen)
            a, b = old(net, c, x), net.forward_with_trace(c, x)
            same += bool(torch.equal(a[0], b[0]) and torch.equal(a[1], b[1]))
        print(f"same bits (velocity and trace) in {same} of {args.trials} random calls")
        for m in args.points:
            x = torch.randn(m, 3, generator=gen)
            calls = max(3, 20000 // m)
            fns = {
                "old": lambda x=x: old(net, c, x),
                "new": lambda x=x: net.forward_with_trace(c, x),
            }
            ms: dict[str, list[float]] = {"old": [], "new": []}
            for _ in range(args.repeat):
                for name, fn in fns.items():
                    fn()
                    t0 = time.thread_time()
                    for _ in range(calls):
                        fn()
                    ms[name].append((time.thread_time() - t0) / calls * 1e3)
            o, n = min(ms["old"]), min(ms["new"])
            print(
                f"{m:6d} points: {args.ref} {o:8.2f} ms, this tree {n:8.2f} ms CPU (x{n / o:.2f})"
            )


if __name__ == "__main__":
    main()
