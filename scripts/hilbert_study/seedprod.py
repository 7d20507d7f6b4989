#!/usr/bin/env python3
"""Issue 16, eleventh pass: the seed's product P_h P_g against the Hilbert map alone, read at
the same calibration, offline from a default run's saved grids (the cache of `suite.py
prepare` and the run folders), meshed as pipelines/seed.toml meshes (no ridge).

Variants per dive (each scored as `hfrecon evaluate` scores a grid):
- `h1`, `h4`: the Hilbert map at the seed's readout (T = 1: the saved T = 4 grid read through
  `fusion.hilbert_weight` 4, as the products read it) and calibrated (T = 4, the saved grid,
  what the eval reports call Hilbert-only);
- `p1c`, `p4c`: P_h P_g with the run's P_g (1 m, trilinear), P_h at T = 1 (what
  pipelines/seed.toml fuses) or T = 4;
- with PG (a `scripts/fusion_study/band.py pg` folder): `p1b`, `p4b` with P_g at cell
  resolution in the band, `p1r`, `p4r` with the same re-encoded latent's 1 m P_g (the band's
  own control: they differ only in where the flow is exact).
- with MASS (a `seedprod.py mass` folder): `p1m<m>` with the same re-encoded latent's 1 m P_g
  calibrated at `prior.mass` m (the share of the shape's mass that P_g >= 0.5 holds).
The prior enters at weight 1 (the seed has no gate); `--gate` takes the run's gate weight.

    seedprod.py score CACHE RUNS OUT.json [--pg DIR/_pg --tag w0.3-s8192] [--mass DIR]
                      [--gate] DIVE ...
    seedprod.py mass RUNS DIR M[,M...] DIVE ...   # the 1 m P_g at each prior.mass M
    seedprod.py add RUNS NAME OUT.json   # a batch run's fused map (its eval.json) as NAME
    seedprod.py table OUT.json[,OUT2.json...] RUNS [H:SEED ...]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from hfrecon import fusion
from hfrecon.config import PipelineConfig
from hfrecon.evaluation import runs
from hfrecon.evaluation.scoring import METHOD_ORDER, evaluate_grids
from hfrecon.expert_calibration import calibrate
from hfrecon.meshing import Mesher
from hfrecon.truth import Truth
from hfrecon.types import GridSpec

SEED_MESHING = {"ridge": False}  # pipelines/seed.toml's [meshing]


def numbers(m: dict) -> dict:
    """The numbers of one scored method (the claims' and the table's)."""
    return {"F": m["surface"]["fscore"], "auc": m["occupancy"]["roc_auc"],
            "cellF": m["cell"]["fscore"], "unseen_recall": m["surface"]["unseen"]["recall"] or 0.0,
            "seen_precision": m["surface"]["seen"]["precision"] or 0.0,
            "occ_fp": m["occluded"]["fp_cells"]}  # fmt: skip


def _score_all(grids: dict, spec, mask, truth, observed, level, mesher) -> dict:
    """Every grid of `grids` scored as `evaluate` scores one, up to 8 a call (each in one of
    the report's method slots, so that the truth's indices are built once a call)."""
    out, names = {}, list(grids)
    for i in range(0, len(names), len(METHOD_ORDER)):
        chunk = dict(zip(METHOD_ORDER, names[i : i + len(METHOD_ORDER)], strict=False))
        rg = runs.RunGrids(Path("."), "seedprod", spec, {k: grids[n] for k, n in chunk.items()},
                           mask)  # fmt: skip
        ev = evaluate_grids(rg, truth, observed=observed, level=level, mesher=mesher)
        for slot, name in chunk.items():
            m = ev.report["methods"][slot]
            out[name] = numbers(m) if "surface" in m else {"skipped": m.get("skipped", "?")}
    return out


def mass(runs_dir: Path, out_dir: Path, masses: list[float], dives: list[str]) -> None:
    """The 1 m P_g of the latent `scripts/fusion_study/band.py pg` encodes (the run's hit
    cells, seed 0), calibrated at each `prior.mass`, at the run's full grid (the run's own P_g
    outside the target box): OUT_DIR/<dive>.npz, one array per mass ("m0.9", ...)."""
    import torch

    from hfrecon.prior.shape_prior import ShapePrior
    from hfrecon.workspace import coarse_spec, upsample

    from ..bench_pg_band import CFG, load_run

    out_dir.mkdir(parents=True, exist_ok=True)
    for d in dives:
        npz = runs_dir / d / f"{d}.fused.npz"
        if (out_dir / f"{d}.npz").exists():
            continue
        torch.manual_seed(0)
        prior = ShapePrior.from_config(CFG.prior)
        target, spec, seen = load_run(npz)
        rng = np.random.default_rng(0)  # band.py's subset of the hit cells
        z = prior.encode(seen[rng.choice(len(seen), min(len(seen), 4096), replace=False)], target)
        cspec = coarse_spec(spec, CFG.fusion.prior_resolution)
        run = np.load(npz)
        m = run["target_mask"]
        ix = np.argwhere(m)
        sub = tuple(slice(int(a), int(b)) for a, b in zip(ix.min(0), ix.max(0) + 1, strict=True))
        grids = {}
        for mm in masses:
            prior.mass = float(mm)
            prior._cal_cache.clear()  # the calibration is cached per latent
            full = np.array(run["prior"], np.float32)
            full[sub] = upsample(prior.occupancy_grid(z, cspec, target), cspec, spec)
            grids[f"m{mm:g}"] = full
        np.savez_compressed(out_dir / f"{d}.npz", **grids)
        print(d, "masses", list(grids), flush=True)


def score(cache: Path, runs_dir: Path, out: Path, pg_dir: Path | None, tag: str, gate: bool,
          dives: list[str], mass_dir: Path | None = None,
          only: list[str] | None = None) -> None:  # fmt: skip
    res = json.loads(out.read_text()) if out.exists() else {}
    for d in dives:
        c = np.load(cache / f"{d}.npz")
        meta = json.loads((cache / f"{d}.json").read_text())
        cfg = PipelineConfig.model_validate(meta["config"])
        for k, v in SEED_MESHING.items():
            setattr(cfg.meshing, k, v)
        nx, ny, nz = (int(s) for s in c["shape"])
        spec = GridSpec(c["origin"], float(c["resolution"]), (nx, ny, nz))
        truth, mask = Truth.load(Path(meta["truth"])), c["mask"]
        z = np.load(runs_dir / d / f"{d}.fused.npz")
        h4 = np.asarray(z["hilbert"], np.float32)
        h1 = calibrate(h4, float(cfg.fusion.hilbert_weight), 0.0, mask)
        w = float(meta.get("prior_weight", 1.0)) if gate else 1.0
        priors = {"c": z["prior"]}
        pg_file = pg_dir / f"{d}-{tag}.npz" if pg_dir is not None else None
        if pg_file is not None and pg_file.exists():
            pg = np.load(pg_file)
            priors |= {"b": pg["band"], "r": pg["coarse"]}
        if mass_dir is not None and (mass_dir / f"{d}.npz").exists():
            mz = np.load(mass_dir / f"{d}.npz")
            priors |= {k: mz[k] for k in mz.files}
        grids = {"h1": h1, "h4": h4}
        prod = fusion.get_rule("product")
        for T, h in (("1", h1), ("4", h4)):
            for src, p in priors.items():
                if T == "4" and src.startswith("m"):
                    continue  # the mass only at the seed's readout
                g = {"hilbert": h, "prior": np.asarray(p, np.float32)}
                grids[f"p{T}{src}"] = fusion.fuse(g, mask, prod, ["hilbert", "prior"],
                                                  prior_weight=w)  # fmt: skip
        mesher, level = Mesher.from_config(cfg.meshing), float(cfg.meshing.level)
        row = res.get(d, {})
        todo = {k: g for k, g in grids.items() if k not in row and (not only or k in only)}
        row |= _score_all(todo, spec, mask, truth, c["observed"], level, mesher)
        row["_prior_weight"] = w
        res[d] = row
        out.write_text(json.dumps(res, indent=1))
        print(d, {k: round(v["F"], 3) for k, v in row.items() if isinstance(v, dict) and "F" in v},
              flush=True)  # fmt: skip


def add(runs_dir: Path, name: str, out: Path) -> None:
    """Record each dive's fused map of a batch run (its eval report) as variant `name`, with the
    run's gate weight, so that `table` sets an end-to-end run beside the offline variants."""
    res = json.loads(out.read_text()) if out.exists() else {}
    for ev_path in sorted(runs_dir.glob("*/*.eval.json")):
        d = ev_path.parent.name
        s = json.loads(next(ev_path.parent.glob("*.summary.json")).read_text())
        gate = (s.get("prior_gate") or {}).get("final") or {}
        row = res.setdefault(d, {})
        row[name] = numbers(json.loads(ev_path.read_text())["methods"]["fused"])
        row[f"_{name}_prior_weight"] = gate.get("weight")
    out.write_text(json.dumps(res, indent=1))


def _eval(runs_dir: Path, d: str) -> dict:
    return json.loads((runs_dir / d / f"{d}.eval.json").read_text())["methods"]


def table(out: Path, runs_dir: Path, pairs: list[str]) -> None:
    """Per dive: baselines (hit counts, hits + mirror, the run's Hilbert-only and default fused)
    and, for each pair H:SEED of variants, F / cell F / AUC and whether SEED >= H (F, AUC), and
    the three claims (1 unseen recall > H, 2 seen precision >= prior-only, 3 occluded FP < H)."""
    res: dict = {}
    for part in str(out).split(","):  # several results files: merged per dive
        for d, row in json.loads(Path(part).read_text()).items():
            res.setdefault(d, {}).update(row)
    for pair in pairs:
        h, s = pair.split(":")
        dives = [d for d in sorted(res) if h in res[d] and s in res[d]]
        print(f"\n{s} against {h}")
        print("| dive | counts F | hits+mirror F | default F | H F / cellF / AUC | "
              "seed F / cellF / AUC | F >= | AUC >= | claims 1 2 3 |")  # fmt: skip
        print("|---" * 9 + "|")
        rows, ok = [], np.zeros(5, int)
        for d in dives:
            ev = _eval(runs_dir, d)
            H, S = res[d][h], res[d][s]
            prior = ev["prior"]["surface"]["seen"]["precision"] if "surface" in ev["prior"] else 0
            cl = (S["unseen_recall"] > H["unseen_recall"], S["seen_precision"] >= prior,
                  S["occ_fp"] < H["occ_fp"])  # fmt: skip
            f_ok, a_ok = S["F"] >= H["F"], S["auc"] >= H["auc"]
            ok += np.array([f_ok, a_ok, *cl], int)
            base = [ev["hit_counts"]["surface"]["fscore"], ev["hits_mirror"]["surface"]["fscore"],
                    ev["fused"]["surface"]["fscore"]]  # fmt: skip
            r = base + [H["F"], H["cellF"], H["auc"], S["F"], S["cellF"], S["auc"]]
            rows.append(r)
            yn = lambda b: "yes" if b else "**no**"  # noqa: E731
            print(f"| {d} | {r[0]:.3f} | {r[1]:.3f} | {r[2]:.3f} | {r[3]:.3f} / {r[4]:.3f} / "
                  f"{r[5]:.3f} | {r[6]:.3f} / {r[7]:.3f} / {r[8]:.3f} | {yn(f_ok)} | {yn(a_ok)} "
                  f"| {' '.join(yn(x) for x in cl)} |")  # fmt: skip
        m, n = np.mean(rows, axis=0), len(rows)
        print(f"| mean of {n} | {m[0]:.3f} | {m[1]:.3f} | {m[2]:.3f} | {m[3]:.3f} / {m[4]:.3f} / "
              f"{m[5]:.3f} | {m[6]:.3f} / {m[7]:.3f} / {m[8]:.3f} | {ok[0]}/{n} | {ok[1]}/{n} | "
              f"{ok[2]} {ok[3]} {ok[4]} of {n} |")  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("cmd", choices=("score", "table", "mass", "add"))
    ap.add_argument("args", nargs="+")
    ap.add_argument("--pg", type=Path, default=None)
    ap.add_argument("--tag", default="w0.3-s8192")
    ap.add_argument("--gate", action="store_true")
    ap.add_argument("--mass", type=Path, default=None)
    ap.add_argument("--only", default="", help="variants to score (comma-separated; all)")
    a = ap.parse_intermixed_args()
    if a.cmd == "score":
        cache, runs_dir, out, *dives = a.args
        score(
            Path(cache),
            Path(runs_dir),
            Path(out),
            a.pg,
            a.tag,
            a.gate,
            dives,
            a.mass,
            [v for v in a.only.split(",") if v] or None,
        )
    elif a.cmd == "add":
        runs_dir, name, out = a.args
        add(Path(runs_dir), name, Path(out))
    elif a.cmd == "mass":
        runs_dir, out_dir, masses, *dives = a.args
        mass(Path(runs_dir), Path(out_dir), [float(m) for m in masses.split(",")], dives)
    else:
        out, runs_dir, *pairs = a.args
        table(Path(out), Path(runs_dir), pairs or ["h4:p1c", "h1:p1c", "h4:p4c"])


if __name__ == "__main__":
    main()
