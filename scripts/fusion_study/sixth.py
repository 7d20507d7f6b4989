"""Issue 16 fusion study, sixth pass: levers applied to the default's fused grid before the ridge
(the default = `levers` variant `d_pf_rlogit_mw3`: pass tally, log-odds ridge, unseen mirror
weight 3), scored like `study score` (RESULTS/<name>/<dive>.json, so `study table` reads them).

    python3 -m scripts.fusion_study.sixth RUNS RESULTS NAME[,NAME...] [--dives a,b]

"blind": cells no ray of the Hilbert map nor of the mirror image reached (P_h = P_m = 0.5): there
`poe_x_prior` is 0.5 P_g <= 0.5 whatever the prior says, so the prior can only remove; the lever
lets P_g speak as a log-odds expert there: P = max(P, sigmoid(logit floor + w g logit P_g)), g the
run's gate weight (0 on ships/boxes: unchanged)."""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from hfrecon import fusion
from hfrecon.meshing import ridge_thin

from .dives import campaign_runs, load_dive, score
from .levers import LEVERS
from .passes import attach_passes, ridge_field
from .study import CAMPAIGN, _write
from .variants import fused_grid, prior_weight

DEFAULT = LEVERS["d_pf_rlogit_mw3"]
TOL = 1e-6


def _logit(p, eps=1e-3):
    p = np.clip(np.asarray(p, np.float64), eps, 1.0 - eps)
    return np.log(p / (1.0 - p))


def blind_prior(dive, fused, w: float, floor: float, near: float = 0, pr: float = 0) -> np.ndarray:
    g = dive.grids
    blind = (np.abs(g["hilbert"] - 0.5) <= TOL) & (np.abs(g["mirror"] - 0.5) <= TOL) & dive.mask
    if near > 0:  # only within `near` cells of a cell with a (mirrored) hit
        from scipy.ndimage import distance_transform_edt

        blind &= np.asarray(distance_transform_edt(g["hits"] <= 0)) <= near
    if pr > 0:  # only on the ridge of P_g itself (smoothed by pr cells)
        pg = np.asarray(g["prior"], np.float32)
        thin = ridge_thin(pg, 0.6, pr, region=blind, field=_logit(pg))
        blind &= (thin == pg) & (pg > 0.5)
    pw = prior_weight(dive, DEFAULT)
    z = _logit(floor) + w * pw * _logit(g["prior"])
    up = 1.0 / (1.0 + np.exp(-z))
    return np.where(blind, np.maximum(fused, up), fused).astype(np.float32)


def build6(dive, opts: dict) -> np.ndarray:
    v = replace(
        DEFAULT,
        ridge_sigma=opts.get("sigma", DEFAULT.ridge_sigma),
        mirror_weight=opts.get("mw", DEFAULT.mirror_weight),
    )
    if "mwg" in opts:  # the unseen mirror's weight rises to mwg where the prior is sure
        return _finish(dive, v, opts, _prior_weighted_mirror(dive, v, opts["mwg"]))
    fused = fused_grid(dive, v) if "tp" not in opts else _tempered(dive, v, opts)
    if "blind" in opts:
        fused = blind_prior(
            dive,
            fused,
            float(opts["blind"]),
            float(opts.get("bfloor", 0.5)),
            float(opts.get("near", 0)),
            float(opts.get("pr", 0)),
        )
    return _finish(dive, v, opts, fused)


def _prior_weighted_mirror(dive, v, top: float) -> np.ndarray:
    """fused_grid with the unseen mirror weight w = mw + (top - mw) clip(2 P_g^g - 1, 0, 1)."""
    g = dive.grids
    pw = prior_weight(dive, DEFAULT)
    conf = (
        np.clip(2.0 * np.asarray(g["prior"], np.float64) ** pw - 1.0, 0.0, 1.0)
        if pw > 0
        else np.zeros(g["prior"].shape)
    )
    w = v.mirror_weight + (top - v.mirror_weight) * conf
    m = np.clip(np.asarray(g["mirror"], np.float64), 1e-12, 1 - 1e-12)
    unseen = np.abs(g["hilbert"] - 0.5) <= TOL
    sharp = 1.0 / (1.0 + np.exp(-w * np.log(m / (1.0 - m))))
    mirror = np.where(unseen & (m > 0.5), sharp, g["mirror"]).astype(np.float32)
    dive2 = replace(dive, grids=g | {"mirror": mirror})
    return fused_grid(dive2, replace(v, mirror_weight=1.0))


def _tempered(dive, v, opts) -> np.ndarray:
    """logit P = logit c + a logit f: the other experts' log-odds (f, `poe_x_prior`) tempered
    where many rays crossed the cell without a return, a = tp + (1 - tp) e, e = exp(-passes / 30)
    ("tpr": the sonar's own passes only, not their mirror image)."""
    c = fused_grid(dive, replace(v, experts=("counts",)))
    o = fused_grid(dive, replace(v, experts=("hilbert", "prior", "mirror")))
    passes = dive.passes[0.3] if "tpr" not in opts else dive.passes["raw"]
    a = opts["tp"] + (1.0 - opts["tp"]) * np.exp(-passes / opts.get("k", 30.0))
    lo = _logit(o)
    if "pos" in opts:  # only the others' claims of occupancy (the halo), not of free space
        a = np.where(lo > 0, a, 1.0)
    z = _logit(c) + a * lo
    g = (1.0 / (1.0 + np.exp(-z))).astype(np.float32)
    return np.where(dive.mask, g, dive.grids["hilbert"]).astype(np.float32)


def _finish(dive, v, opts, fused):
    sigma = dive.mesher.ridge_sigma if v.ridge_sigma is None else v.ridge_sigma
    thin = ridge_thin(fused, dive.level, sigma, field=ridge_field(dive, fused, v.ridge_field))
    if "su" in opts:  # another sigma where the Hilbert map never saw (the mirror's completion)
        su = ridge_thin(
            fused, dive.level, opts["su"], field=ridge_field(dive, fused, v.ridge_field)
        )
        thin = np.where(np.abs(dive.grids["hilbert"] - 0.5) <= TOL, su, thin)
    return fusion.tie_break(thin, dive.grids["hits"], dive.mask, float(v.tie[1]))


def parse(name: str) -> dict:
    """'blind1_bf0.5_s1.2' -> {'blind': 1.0, 'bfloor': 0.5, 'sigma': 1.2}; 'base6': {}."""
    keys = {
        "blind": "blind",
        "bf": "bfloor",
        "s": "sigma",
        "near": "near",
        "mw": "mw",
        "pr": "pr",
        "su": "su",
        "mwg": "mwg",
        "tpr": "tpr",
        "tp": "tp",
        "pos": "pos",
        "k": "k",
    }
    out: dict = {}
    for part in name.split("_")[1:] if name.startswith("x_") else []:
        for k in sorted(keys, key=len, reverse=True):
            if part.startswith(k):
                out[keys[k]] = float(part[len(k) :])
                break
    return out


def main(argv: list[str]) -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("runs", type=Path)
    ap.add_argument("results", type=Path)
    ap.add_argument("names")
    ap.add_argument("--dives", default="")
    a = ap.parse_args(argv)
    sims = campaign_runs(CAMPAIGN)
    names = a.names.split(",")
    for stem in [d for d in a.dives.split(",") if d] or sorted(sims):
        todo = [n for n in names if not (a.results / n / f"{stem}.json").exists()]
        if not todo or not (a.runs / stem / f"{stem}.eval.json").exists():
            continue
        dive = load_dive(a.runs / stem, sims[stem])
        dive.passes = {0.3: attach_passes(dive, a.runs / stem, a.results, 0.3)}
        if any("tpr" in n for n in todo):
            dive.passes["raw"] = attach_passes(dive, a.runs / stem, a.results, 0.3, mirror=False)
        for n in todo:
            t0 = time.perf_counter()
            s = score(dive, build6(dive, parse(n)))
            s |= {"kind": dive.kind, "trajectory": dive.trajectory, "fit": dive.fit}
            _write(a.results / n / f"{stem}.json", s)
            print(f"{stem} {n}: F {s['f']:.3f} cell {s['cell_f']:.3f} AUC {s['auc']:.3f} "
                  f"unseen {s['unseen_recall']:.3f} ({time.perf_counter() - t0:.1f} s)",
                  file=sys.stderr, flush=True)  # fmt: skip


if __name__ == "__main__":
    main(sys.argv[1:])
