"""The flow's parts of a run on their own (issue 18): capture the inputs of every prior run's gate,
P_g grid, completion samples and the final blind-cell prior, then replay them in one process with
the flow's settings changed, timed on this thread's CPU clock (load-free), with each output's
difference from the captured run's.

    nice python3 scripts/bench_flow_parts.py capture --log sample_logs/side_pass.mcap --out work/cap
    nice python3 scripts/bench_flow_parts.py replay --cap work/cap \
        [--variant prior.X=V,prior.Y=W ...] [--repeat 3] [--parts gate,grid,sample,blind]

`capture` runs `hfrecon process`'s default (threads off, every sink) and pickles what each flow
part received (the gate's cloud, target and random stream; the P_g grid's latent and spec; the
samples' latent and seed; the blind step's state, grids and spec) and what it returned. `replay`
builds the prior and the gate from the default config (and from it with each `--variant`'s
overrides), runs each part on the captured inputs, the variants in turn `--repeat` times in this
process, and prints each part's best CPU seconds (and its ratio to the default's) and how far
its output is from the captured one (the gate: score difference in nats, the weight; P_g: max
|difference|, cells >= 0.5 that changed side; the blind step: cells evaluated, max |P_g
difference|). The default's every
output must equal the capture (the bits: a check of the replay itself).
"""

from __future__ import annotations

import argparse
import copy
import pickle
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def _config(log: Path | None, sets: list[str]):
    from hfrecon.config import load_config

    files = [ROOT / "pipelines/default.toml"]
    if log is not None:
        files.append(log.with_suffix(".target.toml"))
    return load_config(files, overrides=sets)


def capture(log: Path, out: Path) -> None:
    """One default run of `log` (threads off) with the flow parts' inputs and outputs pickled."""
    import tempfile

    from hfrecon import fusion_blind, pipeline_parts
    from hfrecon.run import reconstruct

    cfg = _config(log, ["output.threads=false"])
    rec: dict[str, list] = {"gate": [], "grid": [], "sample": [], "blind": []}
    parts, grid_fn, band_fn = (
        pipeline_parts.prior_parts,
        pipeline_parts.prior_grid,
        fusion_blind.band_cells,
    )

    def prior_parts(prior, gate, t, **kw):
        rng = copy.deepcopy(kw["rng"])
        res = parts(prior, gate, t, **kw)
        rec["gate"].append(dict(cloud=kw["cloud"], target=kw["target"], rng=rng, out=res[0]))
        rec["sample"].append(
            dict(latent=res[1], target=kw["target"], seed=kw["seed"], n=kw["schedule"].num_samples,
                 temperature=kw["schedule"].temperature, out=res[3])
        )  # fmt: skip
        return res

    def prior_grid(prior, latent, workspace, schedule, focus):
        res = grid_fn(prior, latent, workspace, schedule, focus)
        rec["grid"].append(
            dict(latent=latent, tspec=workspace.target_spec(), target=workspace.target,
                 resolution=schedule.grid_resolution, out=res)
        )  # fmt: skip
        return res

    def band_cells(prior, state, grids, mask, spec, target, blind, *, seed, temperature, **kw):
        res = band_fn(prior, state, grids, mask, spec, target, blind, seed=seed,
                      temperature=temperature, **kw)  # fmt: skip
        keep = {k: grids[k] for k in ("prior", "hilbert", "mirror")}
        rec["blind"].append(
            dict(state=state, grids=keep, mask=mask, spec=spec, target=target, blind=blind,
                 seed=seed, temperature=temperature, out=res)
        )  # fmt: skip
        return res

    pipeline_parts.prior_parts, pipeline_parts.prior_grid = prior_parts, prior_grid
    fusion_blind.band_cells = band_cells
    import hfrecon.pipeline as P

    P.prior_grid = prior_grid
    with tempfile.TemporaryDirectory() as tmp:
        s = reconstruct(log, cfg, Path(tmp) / "run", force=True).summary
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "parts.pkl", "wb") as f:
        pickle.dump(rec, f, protocol=pickle.HIGHEST_PROTOCOL)
    print(f"captured {', '.join(f'{k} x{len(v)}' for k, v in rec.items())} -> {out}/parts.pkl")
    print("gate:", [g["out"].line() for g in rec["gate"]])
    print("stages:", s["timings_s"])


def _cpu(fn):
    t0 = time.thread_time()
    r = fn()
    return r, time.thread_time() - t0


def replay(cap: Path, variants: list[list[str]], repeat: int, parts: list[str]) -> None:
    """Each captured part again under each variant's config `sets`, the variants in turn
    `repeat` times in this process (A B A B): CPU s and the difference from the capture."""
    runs = [_Replay(cap, sets, parts) for sets in variants]
    for r in range(repeat):
        for v in runs:
            v.once(last=r == repeat - 1)
    base = runs[0].best
    for v in runs:
        each = ", ".join(f"{k} {t:.3f} (x{t / base[k]:.2f})" for k, t in v.best.items())
        total, ref = sum(v.best.values()), sum(base.values())
        print(f"sets {v.sets or ['(default)']}: best CPU s of {repeat}: {each}, "
              f"total {total:.3f} (x{total / ref:.2f})")  # fmt: skip


class _Replay:
    """One variant's prior, gate and blind settings over the captured parts."""

    def __init__(self, cap: Path, sets: list[str], parts: list[str]):
        self.cap, self.sets, self.parts = cap, sets, parts
        self.best: dict[str, float] = {}

    def once(self, last: bool) -> None:
        totals = _replay_once(self.cap, self.sets, self.parts, last)
        for k, v in totals.items():
            self.best[k] = min(self.best.get(k, float("inf")), v)


_CACHE: dict = {}


def _replay_once(cap: Path, sets: list[str], parts: list[str], last: bool) -> dict[str, float]:
    """The captured parts once with `sets`: their CPU s (printed per call when `last`)."""
    import torch

    from hfrecon.fusion_blind import BlindPrior, band_cells
    from hfrecon.pipeline_parts import thread_view
    from hfrecon.prior.gate import PriorGate
    from hfrecon.prior.shape_prior import ShapePrior
    from hfrecon.workspace import coarse_spec, upsample

    if cap not in _CACHE:
        with open(cap / "parts.pkl", "rb") as f:
            _CACHE[cap] = pickle.load(f)
    rec = _CACHE[cap]
    cfg = _config(None, sets)
    torch.set_num_threads(max(cfg.prior.threads, 1))
    prior = ShapePrior.from_config(cfg.prior)
    gate = PriorGate.from_config(cfg.prior, prior.card, cfg.detect)
    blind_cfg = BlindPrior.from_config(cfg.prior)
    totals: dict[str, float] = {}
    lines: list[str] = []
    if "gate" in parts:
        for i, g in enumerate(rec["gate"]):
            d, s = _cpu(lambda g=g: gate(thread_view(prior), g["cloud"], g["target"],
                                          copy.deepcopy(g["rng"])))  # fmt: skip
            totals["gate"] = totals.get("gate", 0.0) + s
            ref = g["out"]
            lines.append(
                f"gate {i}: {s:6.3f} s  draws {d.draws} (run {ref.draws})  score {d.score:.4f}"
                f" ({d.score - ref.score:+.4f})  weight {d.weight:.3f} (run {ref.weight:.3f})"
            )
    if "grid" in parts:
        for i, g in enumerate(rec["grid"]):
            cspec = coarse_spec(g["tspec"], g["resolution"])

            def grid(g=g, cspec=cspec):
                c = prior.occupancy_grid(g["latent"], cspec, g["target"])
                return upsample(c, cspec, g["tspec"])

            p, s = _cpu(grid)
            totals["grid"] = totals.get("grid", 0.0) + s
            ref = g["out"]
            flip = int(np.count_nonzero((p >= 0.5) != (ref >= 0.5)))
            st = prior.last_grid_stats
            lines.append(
                f"grid {i}: {s:6.3f} s  evaluated {st.get('evaluated')} of {st.get('cells')}"
                f"  max|dP| {float(np.abs(p - ref).max()):.2e}  side flips {flip}"
                f"  bits {'=' if np.array_equal(p, ref) else 'differ'}"
            )
    if "sample" in parts:
        for i, g in enumerate(rec["sample"]):
            x, s = _cpu(lambda g=g: prior.sample(
                g["latent"], g["n"], g["target"], seed=g["seed"], temperature=g["temperature"]
            ))  # fmt: skip
            totals["sample"] = totals.get("sample", 0.0) + s
            d = float(np.abs(x - g["out"]).max())
            lines.append(f"sample {i}: {s:6.3f} s  max|dx| {d:.2e} m")
    if "blind" in parts and blind_cfg is not None:
        for i, g in enumerate(rec["blind"]):
            prior.calibration(g["state"].latent)  # cached in the run by its P_g grid

            def blind(g=g):
                return band_cells(prior, g["state"], g["grids"], g["mask"], g["spec"],
                                  g["target"], blind_cfg, seed=g["seed"],
                                  temperature=g["temperature"])  # fmt: skip

            (pg, cell, stats), s = _cpu(blind)
            totals["blind"] = totals.get("blind", 0.0) + s
            rpg, rcell, rstats = g["out"]
            both = cell & rcell
            same = np.array_equal(pg, rpg) and np.array_equal(cell, rcell)
            d = float(np.abs(pg[both] - rpg[both]).max()) if both.any() else 0.0
            flip = int(np.count_nonzero((pg[both] >= 0.9) != (rpg[both] >= 0.9)))
            lines.append(
                f"blind {i}: {s:6.3f} s  cells {stats['blind_cells']} (run "
                f"{rstats['blind_cells']})  max|dP| {d:.2e}  >=0.9 flips {flip}"
                f"  bits {'=' if same else 'differ'}"
            )
    if last:
        print(f"sets {sets or ['(default)']}:")
        print("\n".join(lines))
    return totals


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("capture")
    c.add_argument("--log", type=Path, default=ROOT / "sample_logs/side_pass.mcap")
    c.add_argument("--out", type=Path, required=True)
    r = sub.add_parser("replay")
    r.add_argument("--cap", type=Path, required=True)
    r.add_argument(
        "--variant", action="append", default=[],
        help="comma-separated KEY=VALUE overrides of one variant (repeatable; the default first)",
    )  # fmt: skip
    r.add_argument("--repeat", type=int, default=1)
    r.add_argument("--parts", default="gate,grid,sample,blind")
    a = ap.parse_args()
    if a.cmd == "capture":
        capture(a.log, a.out)
    else:
        variants = [[]] + [[kv for kv in v.split(",") if kv] for v in a.variant]
        replay(a.cap, variants, max(1, a.repeat), a.parts.split(","))


if __name__ == "__main__":
    main()
