"""The prior's ODE solver per use: error against a tight solve, function evaluations, CPU time.

    nice -n 10 python3 scripts/bench_prior_solver.py RUN.fused.npz [...] \
        --solvers dopri5@1e-3 rk4:4 midpoint:4 euler:8

For each finished run (its fused.npz: target pose, target mask, hit counts; `bench_pg_band.py`'s
`load_run`) the shipped prior (float32, 1 torch thread, `process`'s settings) encodes the
measured points (`prior.encoder_points` of them), then each of the prior's four uses is solved
with every solver and compared with the reference (float64 weights, dopri5 at `--ref-tol`):

- gate: log p of `prior.gate_points` measured points (model units) and the gate's score (trimmed
  mean over the points of log p minus the calibration level, each solver with its own level);
- calibration: the HDR level and width from `prior.calibration_samples` decoded samples;
- P_g: the coarse grid (`fusion.prior_resolution` cells over the target sub-grid) through each
  solver's own calibration: max / p99 |dP|;
- samples: `prior.num_samples` decoded completion samples at `prior.temperature`: max / mean
  position error in metres.

NFE = calls of the ODE net per chunk (the whole batch shares them); CPU = this process's CPU
seconds (one torch thread: the work done, whatever else the machine runs). A solver is
"dopri5@TOL" (adaptive, atol = rtol = TOL, the per-point max norm) or "NAME:STEPS" (fixed grid).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_pg_band import load_run  # noqa: E402

from hfrecon.config import load_config  # noqa: E402
from hfrecon.prior import density as D  # noqa: E402
from hfrecon.prior.calibration import calibrate  # noqa: E402
from hfrecon.prior.gate import trimmed_mean  # noqa: E402
from hfrecon.prior.pointflow import ODENet  # noqa: E402
from hfrecon.prior.shape_prior import ShapePrior, settings  # noqa: E402
from hfrecon.workspace import coarse_spec  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
CFG = load_config([ROOT / "pipelines/default.toml"])
NFE = [0]


def _count(fn):
    def wrapped(self, *a, **kw):
        NFE[0] += 1
        return fn(self, *a, **kw)

    return wrapped


ODENet.forward_with_trace = _count(ODENet.forward_with_trace)  # pyright: ignore


def parse(s: str) -> tuple[str, float]:
    """(torchdiffeq method name for density.py, tol) of 'dopri5@1e-3' or 'rk4:4'."""
    name, _, tol = s.partition("@")
    return name, float(tol) if tol else 1e-3


def uses(model, z, inputs, solver: str, chunk: int) -> tuple[dict, dict, dict]:
    """Each use solved with one solver: (values, NFE, CPU s) per use."""
    method, tol = parse(solver)
    kw: dict = dict(atol=tol, rtol=tol, chunk=chunk, method=method)
    p = next(model.parameters())
    zt = torch.as_tensor(z, dtype=p.dtype)
    vals, nfe, cpu = {}, {}, {}

    def run(name, fn):
        NFE[0] = 0
        c0 = time.process_time()
        vals[name] = fn()
        cpu[name], nfe[name] = time.process_time() - c0, NFE[0]

    run("gate", lambda: D.log_density(model, zt, inputs["gate"], **kw).double().numpy())
    run("calib", lambda: D.decode(model, zt, inputs["w_cal"], **kw)[1].double().numpy())
    run("grid", lambda: D.log_density(model, zt, inputs["cells"], **kw).double().numpy())
    run("samples", lambda: D.decode(model, zt, inputs["w_smp"], **kw)[0].double().numpy())
    return vals, nfe, cpu


def scores(vals: dict, mass: float, trim: float) -> dict:
    cal = calibrate(vals["calib"], mass)
    return dict(
        cal=cal,
        score=trimmed_mean(vals["gate"] - cal.level, trim),
        pg=cal(vals["grid"]),
    )


def bench(path: Path, prior: ShapePrior, ref_model, a) -> list[dict]:
    target, spec, seen = load_run(path)
    pc = CFG.prior
    rng = np.random.default_rng(0)
    enc = seen[np.sort(rng.choice(len(seen), min(len(seen), pc.encoder_points), replace=False))]
    z = prior.encode(enc, target)
    gate_pts = seen[np.sort(rng.choice(len(seen), min(len(seen), pc.gate_points), replace=False))]
    cspec = coarse_spec(spec, CFG.fusion.prior_resolution)
    inputs = dict(
        gate=torch.from_numpy(prior.to_model(gate_pts, target)),
        w_cal=torch.from_numpy(
            np.random.default_rng(prior.calibration_seed).standard_normal(
                (prior.calibration_samples, 3)
            )
        ),
        cells=torch.from_numpy(prior.to_model(cspec.centres(), target)),
        w_smp=torch.from_numpy(
            pc.temperature * np.random.default_rng(0).standard_normal((pc.num_samples, 3))
        ),
    )
    metres = float(target.size[0]) * prior.std
    ref, _, ref_cpu = uses(ref_model, z, inputs, f"dopri5@{a.ref_tol}", prior.chunk)
    rs = scores(ref, prior.mass, pc.gate_trim)
    rows = []
    for solver in a.solvers:
        best = None
        for _ in range(a.repeat):
            v, nfe, cpu = uses(prior.model, z, inputs, solver, prior.chunk)
            best = (
                (v, nfe, cpu) if best is None or sum(cpu.values()) < sum(best[2].values()) else best
            )
        assert best is not None
        v, nfe, cpu = best
        s = scores(v, prior.mass, pc.gate_trim)
        dpg = np.abs(s["pg"] - rs["pg"])
        dx = np.linalg.norm(v["samples"] - ref["samples"], axis=1) * metres
        rows.append(
            dict(
                log=path.stem.replace(".fused", ""),
                solver=solver,
                gate_dlogp=float(np.abs(v["gate"] - ref["gate"]).max()),
                gate_dscore=abs(s["score"] - rs["score"]),
                cal_dlevel=abs(s["cal"].level - rs["cal"].level),
                cal_dwidth=abs(s["cal"].width - rs["cal"].width),
                pg_max=float(dpg.max()),
                pg_p99=float(np.quantile(dpg, 0.99)),
                smp_max_m=float(dx.max()),
                smp_mean_m=float(dx.mean()),
                nfe=nfe,
                cpu=cpu,
                cells=len(inputs["cells"]),
            )
        )
        r = rows[-1]
        print(
            f"{r['log']:>16} {solver:>13} | gate dlogp {r['gate_dlogp']:.4f} dscore "
            f"{r['gate_dscore']:.4f} | cal dlevel {r['cal_dlevel']:.4f} dwidth "
            f"{r['cal_dwidth']:.4f} | P_g max {r['pg_max']:.4f} p99 {r['pg_p99']:.4f} | "
            f"samples max {r['smp_max_m'] * 1000:.1f} mm mean {r['smp_mean_m'] * 1000:.2f} mm | "
            f"NFE g/c/p/s {nfe['gate']}/{nfe['calib']}/{nfe['grid']}/{nfe['samples']} | CPU s "
            f"{cpu['gate']:.2f}/{cpu['calib']:.2f}/{cpu['grid']:.2f}/{cpu['samples']:.2f} "
            f"({r['cells']} cells)",
            flush=True,
        )
    print(f"{'':>16} reference CPU s {sum(ref_cpu.values()):.1f}", flush=True)
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n")[0])
    ap.add_argument("runs", nargs="+", type=Path, help="fused.npz of finished runs")
    ap.add_argument("--solvers", nargs="+", default=["dopri5@1e-3", "rk4:4", "midpoint:4"])
    ap.add_argument("--ref-tol", type=float, default=1e-7)
    ap.add_argument("--repeat", type=int, default=1, help="runs of each solver; the fastest kept")
    a = ap.parse_args()
    torch.set_num_threads(1)
    prior = ShapePrior.load(
        CFG.prior.weights, dtype="float32", **(settings(CFG.prior) | {"threads": 1})
    )
    ref = ShapePrior.load(
        CFG.prior.weights, dtype="float64", **(settings(CFG.prior) | {"threads": 1})
    )
    for path in a.runs:
        bench(path, prior, ref.model, a)


if __name__ == "__main__":
    main()
