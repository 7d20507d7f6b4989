"""Validation numbers of a shape-prior weights file on the `val` split (the model card's table).

    python3 scripts/eval_prior.py [--weights hfrecon/prior/weights/aircraft.pt]
        [--recipe pipelines/prior-aircraft.toml] [--nll-points 512] [--samples 8192]
        [--temperatures 1.0,0.8] [--out work/prior/eval.json]
        [--split train --names T-38/,c182/Models/c182.ac,E90/]

`--split train --names ...` scores named `train` shapes the same way (the three aircraft the
development suite sets aside from `train`: the prior was trained on them, view 0 included, so
their numbers are a training-set fit, not a held-out one).

Half view = the side-pass view (view 0 of the dataset: a track parallel to x, to port and
above). All numbers are in the unit-length target frame (length 1). NLL: exact log-density
(dopri5, atol = rtol = 1e-5) on a random subsample of `--nll-points` points of each full val
shape, conditioned on the half view; next to it a Gaussian KDE of the half view itself, its
bandwidth chosen on `train`. Completion: Chamfer and F / precision / recall at 0.01 and 0.02 of
the bbox diagonal against the full shape, for the partial input, partial + mirror, the prior's
decoded samples, and partial + prior samples where the input has none (farther than 0.02 diag
from every input point; from the first 1024 and from all `--samples` samples; "dense": only
samples in the denser half by their own log-density). Recall on the UNSEEN truth points,
split into wing-like (|y| > 0.08) and body (|y| <= 0.08) parts and by side, says where the
mirror or the prior wins.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from hfrecon.prior.checkpoint import load_prior_weights
from hfrecon.prior.dataset import Normalisation, build_dataset
from hfrecon.prior.density import decode, log_density
from hfrecon.prior.metrics import (
    bbox_diagonal,
    choose_bandwidth,
    completion_scores,
    kde_log_density,
    nn_dist,
)
from hfrecon.prior.partial import mirror_y
from hfrecon.prior.recipe import data_paths, load_recipe


def encode(model, norm, pts_unit, n, mirror, seed=0):
    """Latent (zdim,) of a partial cloud in the unit frame (encoder fed as in training)."""
    rng = np.random.default_rng(seed)
    m = n // 2 if mirror else n
    p = pts_unit[rng.choice(len(pts_unit), m, replace=len(pts_unit) < m)]
    if mirror:
        p = np.concatenate([p, mirror_y(p)])
    with torch.no_grad():
        return model.encode(torch.from_numpy(norm.to_model(p)[None].astype(np.float32)))[0][0]


def nll_unit(model, norm, z, q_unit):
    """Mean negative log-density per point, unit frame (change of variables: + 3 log std)."""
    lp = log_density(model, z, torch.from_numpy(norm.to_model(q_unit).astype(np.float32)))
    return float(-(lp.double().numpy() - 3 * np.log(norm.std)).mean())


def samples_unit(model, norm, z, n, temperature, seed=0):
    """n decoded samples (dopri5) in the unit frame and their model log-density (n,)."""
    w = temperature * torch.randn((n, 3), generator=torch.Generator().manual_seed(seed))
    x, lp = decode(model, z, w)
    return norm.to_unit(x.double().numpy()), lp.double().numpy()


def unseen_recall(pred, truth, seen, thr):
    """Recall at thr of the unseen truth points, by part (wing |y|>0.08 / body) and side."""
    hit = nn_dist(truth, pred) <= thr
    wing = np.abs(truth[:, 1]) > 0.08
    parts = {
        "unseen": ~seen,
        "unseen_wing_starboard": ~seen & wing & (truth[:, 1] < 0),
        "unseen_wing_port": ~seen & wing & (truth[:, 1] >= 0),
        "unseen_body": ~seen & ~wing,
    }
    return {k: float(hit[m].mean()) if m.any() else float("nan") for k, m in parts.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--weights", default="hfrecon/prior/weights/aircraft.pt")
    ap.add_argument("--recipe", default="pipelines/prior-aircraft.toml")
    ap.add_argument("--data-root", help="where flightgear-data-ai was unpacked (data.root)")
    ap.add_argument("--nll-points", type=int, default=512)
    ap.add_argument("--samples", type=int, default=8192)
    ap.add_argument("--temperatures", default="1.0,0.8")
    ap.add_argument("--out", default="work/prior/eval.json")
    ap.add_argument("--only", default="", help="Comma-separated val indices (a shard).")
    ap.add_argument("--split", default="val", choices=["val", "train"], help="Shapes to score.")
    ap.add_argument(
        "--names", default="", help="Comma-separated substrings of mesh paths: only these shapes."
    )
    ap.add_argument("--merge", nargs="*", default=None, help="Merge shard JSONs and print.")
    args = ap.parse_args()
    if args.merge:
        parts = [json.loads(Path(f).read_text()) for f in args.merge]
        result = {**parts[0], "per_shape": [r for p in parts for r in p["per_shape"]]}
        return summarise(result, args.out)
    torch.set_num_threads(1)
    t0 = time.time()
    w = load_prior_weights(args.weights)
    model, norm, card = w["model"], Normalisation(*w["normalisation"]), w["card"]
    mirror = "mirror" in str(card.get("encoder_input", ""))
    enc_n = int(card.get("encoder_points", 512))
    d = load_recipe(
        args.recipe, {"data": {"root": args.data_root}} if args.data_root else None
    ).data
    paths = data_paths(d)
    sets = build_dataset(
        paths, d.cache_dir, n_points=d.points_per_shape, n_views=d.views_per_shape, seed=d.seed
    )
    train, val = sets["train"], sets[args.split]
    rng = np.random.default_rng(0)

    # KDE bandwidth on train: half view -> full-shape subsample
    pairs = []
    for s in range(0, len(train), 3):  # every third train shape: the bandwidth is smooth in h
        q = train.points[s, rng.choice(train.points.shape[1], args.nll_points, replace=False)]
        pairs.append((train.points[s, train.views[s, 0]].astype(np.float64), q.astype(np.float64)))
    cands = np.geomspace(0.002, 0.08, 12)
    h, h_scores = choose_bandwidth(pairs, cands)

    temps = [float(t) for t in args.temperatures.split(",")]
    rows = []
    only = [int(i) for i in args.only.split(",")] if args.only else list(range(len(val)))
    if args.names:
        wanted = [n for n in args.names.split(",") if n]
        only = [i for i in only if any(n in val.names[i] for n in wanted)]
        if len(only) != len(wanted):
            raise SystemExit(f"--names {args.names}: matched {[val.names[i] for i in only]}")
    for s in only:
        truth = val.points[s].astype(np.float64)
        seen = val.views[s, 0]
        part = truth[seen]
        diag = bbox_diagonal(truth)
        q = truth[rng.choice(len(truth), args.nll_points, replace=False)]
        z = encode(model, norm, part, enc_n, mirror)
        z_full = encode(model, norm, truth, enc_n, False)
        other = val.points[(s + 1) % len(val)]
        z_other = encode(model, norm, other[val.views[(s + 1) % len(val), 0]], enc_n, mirror)
        row = {
            "name": val.names[s].split("/")[-1],
            "seen_share": float(seen.mean()),
            "nll_prior_half": nll_unit(model, norm, z, q),
            "nll_prior_full_input": nll_unit(model, norm, z_full, q),
            "nll_prior_half_nomirror": nll_unit(
                model, norm, encode(model, norm, part, enc_n, False), q
            ),
            "nll_prior_other_shape": nll_unit(model, norm, z_other, q),
            "nll_kde_half": float(-kde_log_density(part, q, h).mean()),
        }
        cands_pred = {"partial": part, "partial+mirror": np.concatenate([part, mirror_y(part)])}
        for T in temps:
            x, lp = samples_unit(model, norm, z, args.samples, T)
            cands_pred[f"prior@T{T:g}"] = x
            for n in sorted({1024, args.samples}):
                xs, far = x[:n], nn_dist(x[:n], part) > 0.02 * diag
                cands_pred[f"partial+prior@T{T:g}/n{n}"] = np.concatenate([part, xs[far]])
                # only the denser half of the samples: the prior's confident parts
                dense = far & (lp[:n] >= np.median(lp[:n]))
                cands_pred[f"partial+prior@T{T:g}/n{n}/dense"] = np.concatenate([part, xs[dense]])
        for name, pred in cands_pred.items():
            for k, v in completion_scores(pred, truth).items():
                row[f"{name}/{k}"] = v
            for k, v in unseen_recall(pred, truth, seen, 0.02 * diag).items():
                row[f"{name}/recall@0.02/{k}"] = v
        rows.append(row)
        print(
            f"{row['name']}: nll prior {row['nll_prior_half']:.3f} kde {row['nll_kde_half']:.3f}"
            f"  F@0.02 partial {row['partial/f@0.02']:.3f} mirror "
            f"{row['partial+mirror/f@0.02']:.3f} prior {row[f'prior@T{temps[0]:g}/f@0.02']:.3f}"
            f" partial+prior {row[f'partial+prior@T{temps[0]:g}/n1024/f@0.02']:.3f}",
            flush=True,
        )
    result = {
        "weights": args.weights,
        "split": args.split,
        "kde_bandwidth": h,
        "kde_bandwidth_scores": h_scores,
        "nll_points_per_shape": args.nll_points,
        "samples": args.samples,
        "per_shape": rows,
        "wall_s": time.time() - t0,
    }
    summarise(result, args.out)


def summarise(result: dict, out: str) -> None:
    """Mean over shapes, written to `out` (JSON) and printed as the model card's table."""
    rows, h = result["per_shape"], result["kde_bandwidth"]
    keys = [k for k in rows[0] if k != "name"]
    mean = {k: float(np.nanmean([r[k] for r in rows])) for k in keys}
    result["mean"] = mean
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    Path(out).write_text(json.dumps(result, indent=1))
    split = result.get("split", "val")
    print(f"\n{split} mean over {len(rows)} shapes (unit-length frame; KDE bandwidth {h:.4f}):")
    print(
        f"  NLL/point: prior|half {mean['nll_prior_half']:.3f}  prior|full "
        f"{mean['nll_prior_full_input']:.3f}  prior|other shape "
        f"{mean['nll_prior_other_shape']:.3f}  KDE(half) {mean['nll_kde_half']:.3f}"
    )
    if "nll_prior_half_nomirror" in mean:
        print(f"  half without mirror {mean['nll_prior_half_nomirror']:.3f}")
    print(
        f"  {'input':<34}{'CD':>8}{'F@.01':>8}{'F@.02':>8}{'P@.02':>8}{'R@.02':>8}"
        f"{'Ru wingS':>9}{'Ru wingP':>9}{'Ru body':>9}"
    )
    names = sorted(
        {k.split("/chamfer")[0] for k in keys if k.endswith("/chamfer")}, key=lambda n: (len(n), n)
    )
    for name in names:

        def g(k, name=name):
            return mean[f"{name}/{k}"]

        print(
            f"  {name:<34}{g('chamfer'):8.4f}{g('f@0.01'):8.3f}{g('f@0.02'):8.3f}"
            f"{g('precision@0.02'):8.3f}{g('recall@0.02'):8.3f}"
            f"{g('recall@0.02/unseen_wing_starboard'):9.3f}"
            f"{g('recall@0.02/unseen_wing_port'):9.3f}{g('recall@0.02/unseen_body'):9.3f}"
        )


if __name__ == "__main__":
    main()
