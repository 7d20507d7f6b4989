"""Issue 16 fusion study: the fused-map variants, re-fused offline from a dive's expert grids.

A variant is a name -> Variant; `build(dive, variant)` returns the grid `process` would write and
mesh (fused, then ridge-thinned where the variant says). Everything goes through hfrecon's own
`fusion.fuse` / rules / `count_expert` and `meshing.ridge_thin`, so a variant chosen here is a
config of the pipeline, not a re-implementation."""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from hfrecon import fusion, tie_order
from hfrecon.meshing import ridge_thin

from .dives import Dive
from .passes import floor_counts, ridge_field, subtract_passes

UNKNOWN_EPS = 1e-6  # the Hilbert map is exactly 0.5 where no ray came near (unseen)


@dataclass(frozen=True)
class Variant:
    """One fused map: rule, experts, count scale and weight, prior weight, ridge thinning."""

    rule: str = "counts_x_fused"  # a name of fusion.RULES, or "weighted" (count_weight)
    experts: tuple[str, ...] = ("hilbert", "prior", "mirror", "counts")
    count_scale: float = 3.0
    count_weight: float = 1.0  # weight of logit P_c in counts_x_fused
    prior: str = "1"  # "1", "0", "gate": 0 on ship/box dives (what issue 17's gate gives), or
    # "run": the weight the run's own gate gave (summary.json)
    count_floor_unexplained: float | None = None  # the floor at prior weight 0 (None: the same)
    adaptive: tuple[float, float, float, float] = ()  # type: ignore[assignment]
    # (share, quantile, lo, hi): count scale = clip(share * quantile q of the counts of the cells
    # with a hit, lo, hi) per dive (more hits per surface cell: 2 hits say less)
    prior_sym: str = ""  # "max" / "mean": P_g with its own mirror image (a symmetric shape)
    fused_sym: str = ""  # "unseen": where P_h is unknown, max(fused, fused at the mirror image)
    local_scale: tuple = ()  # (share, size, lo, hi): per-cell count scale clip(share * the
    # most hits in the size^3 cells around, lo, hi): beside a much-hit cell 2 hits are noise
    floor_seen: float | None = None  # the count floor in cells the Hilbert map saw (P_h not
    # exactly 0.5); count_floor stays the floor in the never-seen cells
    ridge_sigma: float | None = None  # None: the run's meshing.ridge_sigma
    spread: tuple = ()  # (mode, sigma): below the level, where no face-neighbour reaches it (the
    # mesh cannot change), P -> max(P, G_sigma * P) ("max") or G_sigma * P ("repl"), < level
    mirror_weight: float = 1.0  # P_m -> sigmoid(w logit P_m) where P_h is unknown (unseen side)
    # and P_m > 0.5 (hfrecon's fusion.mirror_weight_unseen)
    mirror_weight_free: float | None = None  # the weight where P_m < 0.5 (None: left as it is)
    tie: tuple = ()  # (signal, length cells[, eps]): below 0.5, P + eps exp(-d / length), d the
    # distance to the nearest (mirrored) hit ("hit") or to the hits' convex hull ("hull"): an
    # order for the cells no expert has information on (levers.py); eps 1e-4 by default
    mirror_half: float = 0.0  # > 0: mirror_weight only on the target's unseen half (the far side
    # of the symmetry plane from the sonar, where this share of the frames was on one side)
    mirror_local: int = 0  # > 0: mirror_weight only where the mirror saw more of the size^3
    # neighbourhood than the Hilbert map did (P_m known in more cells than P_h): grids only
    as_run: bool = False  # the run's own fused grid (the check that the harness reproduces it)
    ridge: str = "all"  # "none", "all", "seen" (only cells the sonar saw are thinned)
    mirror: str = "all"  # "all", or "unseen": the mirror expert only where P_h is unknown
    counts_unseen: str = "free"  # "free" (P_c of 0 hits everywhere) or "unknown": 0.5 where
    # no hit fell and the sonar never saw the cell (no ray reached it, so 0 hits says nothing)
    count_floor: float = 0.0  # P_c raised to at least this: 0 hits costs logit(floor), not -6.9
    count_reach: int = 0  # > 0: P_c = 0.5 (no information) where no hit lies within this many
    # cells (the zero count only speaks for the shell around counted hits, not the unseen side)
    logistic: dict[str, float] = field(default_factory=dict)  # fitted weights (see fit.py)
    passes: tuple = ()  # (stop m, beta): hits -> max(hits - beta passes, 0), passes = the rays
    # that crossed the cell before `stop` short of their hit (passes.py; fourth pass)
    ridge_field: str = ""  # the field whose ridge is tested: "" (P itself), "logit" (its
    # log-odds: a saturated count expert keeps its peak), "hits" (the (mirrored) hit counts)
    pass_floor: tuple = ()  # (stop m, k, lo): the count floor in a cell falls from the rule's
    # towards lo as exp(-passes / k): rays through a cell without a return say it is free
    min_faces: int = 0  # > 0: meshing.min_component_faces (scored with it; 0: the run's)
    note: str = ""


def observed(dive: Dive) -> np.ndarray:
    """Cells the sonar saw: the Hilbert map is not exactly unknown there."""
    return np.abs(dive.grids["hilbert"] - 0.5) > UNKNOWN_EPS


def _logit(p: np.ndarray, eps: float) -> np.ndarray:
    q = np.clip(np.asarray(p, np.float64), eps, 1.0 - eps)
    return np.log(q / (1.0 - q))


def _weighted_rule(weight: float):
    def rule(experts: dict[str, np.ndarray]) -> np.ndarray:
        others = {k: v for k, v in experts.items() if k != "counts"}
        if "counts" not in experts:
            return fusion.poe_x_prior(others)
        z = weight * _logit(experts["counts"], 1e-3) + _logit(fusion.poe_x_prior(others), 1e-3)
        return 1.0 / (1.0 + np.exp(-z))

    return rule


def _logistic_rule(w: dict[str, float]):
    """Tempered log-linear PoE: sigmoid(b + sum_i w_i logit p_i) (p_g clipped like P_c)."""

    def rule(experts: dict[str, np.ndarray]) -> np.ndarray:
        z = np.full(len(next(iter(experts.values()))), w.get("bias", 0.0))
        for k, v in experts.items():
            z = z + w.get(k, 0.0) * _logit(v, 1e-3)
        return 1.0 / (1.0 + np.exp(-z))

    return rule


def prior_weight(dive: Dive, v: Variant) -> float:
    """The prior's fusion weight the variant gives this dive."""
    if v.prior == "gate":
        return 1.0 if dive.kind == "aircraft" else 0.0
    if v.prior == "run":
        return dive.prior_weight
    return float(v.prior)


def count_scale(dive: Dive, v: Variant) -> float:
    """The variant's count scale on this dive (fixed, or from the dive's own hit counts)."""
    if not v.adaptive:
        return v.count_scale
    share, q, lo, hi = v.adaptive
    hits = dive.grids["hits"][dive.mask]
    n = hits[hits > 0]
    return float(np.clip(share * np.quantile(n, q), lo, hi)) if len(n) else v.count_scale


def fused_grid(dive: Dive, v: Variant) -> np.ndarray:
    """The fused grid before thinning."""
    g = dive.grids
    grids = {"hilbert": g["hilbert"], "prior": g["prior"], "mirror": g["mirror"]}
    if v.mirror_weight != 1.0:  # hfrecon's own (fusion.mirror_weight_unseen)
        grids["mirror"] = fusion.unseen_mirror(grids, v.mirror_weight)["mirror"]
        if v.mirror_half > 0:
            from .levers import unseen_half

            far = unseen_half(dive, v.mirror_half)
            grids["mirror"] = np.where(far, grids["mirror"], g["mirror"])
        if v.mirror_local > 0:  # hfrecon's own (fusion.mirror_weight_reach)
            base = {"hilbert": g["hilbert"], "mirror": g["mirror"]}
            w, k = v.mirror_weight, int(v.mirror_local)
            grids["mirror"] = fusion.local_unseen_mirror(base, dive.mask, w, k)
        if v.mirror_weight_free is not None:  # the free side too (measured, not shipped)
            z = v.mirror_weight_free * _logit(g["mirror"], 1e-12)
            free = (1.0 / (1.0 + np.exp(-z))).astype(np.float32)
            down = ~observed(dive) & (g["mirror"] < 0.5)
            grids["mirror"] = np.where(down, free, grids["mirror"])
    if v.prior_sym:
        pm = mirrored(dive, g["prior"], fill=0.0)
        pm = np.where(pm > 0, pm, g["prior"])
        grids["prior"] = (np.maximum(g["prior"], pm) if v.prior_sym == "max" else
                          0.5 * (g["prior"] + pm)).astype(np.float32)  # fmt: skip
    if v.mirror == "unseen":
        grids["mirror"] = np.where(observed(dive), np.float32(0.5), g["mirror"])
    hits = subtract_passes(dive, v.passes, g["hits"])
    grids["counts"] = fusion.count_expert(hits, count_scale(dive, v))
    if v.local_scale:
        from scipy.ndimage import maximum_filter

        share, size, lo, hi = v.local_scale
        near = maximum_filter(np.minimum(g["hits"], 1e3), size=int(size))
        s = np.clip(share * near, lo, hi)
        grids["counts"] = (1.0 - np.exp(-g["hits"] / s)).astype(np.float32)
    if v.counts_unseen in ("unknown", "hfree"):
        seen = observed(dive) if v.counts_unseen == "unknown" else dive.grids["hilbert"] < 0.5
        blind = (g["hits"] == 0) & ~seen
        grids["counts"] = np.where(blind, np.float32(0.5), grids["counts"])
    if v.floor_seen is not None:
        # below the rule's floor only where the sonar saw: max(P_c, floor) is then the rule's
        seen = observed(dive)
        lo = np.where(seen, np.float32(v.floor_seen), np.float32(v.count_floor))
        grids["counts"] = np.maximum(grids["counts"], lo).astype(np.float32)
        v = replace(v, count_floor=min(v.floor_seen, v.count_floor),
                    count_floor_unexplained=None if v.count_floor_unexplained is None else
                    min(v.floor_seen, v.count_floor_unexplained))  # fmt: skip
    if v.pass_floor:
        top = v.count_floor
        if v.count_floor_unexplained is not None:
            w = prior_weight(dive, v)
            top = v.count_floor_unexplained + w * (v.count_floor - v.count_floor_unexplained)
        grids["counts"] = floor_counts(dive, v.pass_floor, grids["counts"], top, observed(dive))
        v = replace(v, count_floor=0.0, count_floor_unexplained=None)
    if v.count_reach > 0:
        from scipy.ndimage import maximum_filter

        near = maximum_filter(g["hits"] > 0, size=2 * v.count_reach + 1)
        grids["counts"] = np.where(near, grids["counts"], np.float32(0.5))
    if v.logistic:
        rule = _logistic_rule(v.logistic)
    elif v.rule == "weighted":
        rule = _weighted_rule(v.count_weight)
    elif v.count_floor_unexplained is not None:
        rule = fusion.PriorWeightedFloor(
            with_prior=v.count_floor, without_prior=v.count_floor_unexplained
        )
    else:
        rule = fusion.make_rule(v.rule, count_floor=v.count_floor)  # pyright: ignore[reportArgumentType]
    return fusion.fuse(grids, dive.mask, rule, list(v.experts), prior_weight=prior_weight(dive, v))


def build(dive: Dive, v: Variant) -> np.ndarray:
    """The grid `process` writes and meshes for this variant."""
    if v.as_run:
        return dive.grids["fused"]
    fused = fused_grid(dive, v)
    if v.tie and v.tie[0] == "hitfar":  # only beyond the ridge test's reach of P > 0.5
        from scipy.ndimage import maximum_filter

        near = maximum_filter(fused > 0.5, size=13)
        tb = fusion.tie_break(fused, dive.grids["hits"], dive.mask, float(v.tie[1]))
        fused = np.where(near, fused, tb)
    elif v.tie and v.tie[0] != "hit" and not str(v.tie[0]).endswith("post"):
        from .levers import tie_signal

        eps = float(v.tie[2]) if len(v.tie) > 2 else fusion.TIE_EPS
        low = dive.mask & (fused < 0.5 - 2 * eps)
        fused = np.where(low, fused + eps * tie_signal(dive, v.tie), fused).astype(np.float32)
    if v.fused_sym:
        fm = mirrored(dive, fused, fill=0.0)
        unseen = ~observed(dive) & dive.mask
        fused = np.where(unseen, np.maximum(fused, fm), fused).astype(np.float32)
    if v.ridge == "none":
        return fused
    sigma = dive.mesher.ridge_sigma if v.ridge_sigma is None else v.ridge_sigma
    thin = ridge_thin(fused, dive.level, sigma, field=ridge_field(dive, fused, v.ridge_field))
    if v.ridge == "seen":
        seen = observed(dive)
        thin = np.where(seen, thin, fused)
    if v.tie and v.tie[0] in ("hit", "hitpost"):  # hfrecon's own (fusion.order_ties)
        keep = tie_order.TIE_KEEP
        tie = list(v.tie)
        tie_order.TIE_KEEP = int(tie[2]) if len(tie) > 2 else keep
        try:
            thin = fusion.tie_break(thin, dive.grids["hits"], dive.mask, float(tie[1]))
        finally:
            tie_order.TIE_KEEP = keep
    elif v.tie and str(v.tie[0]).endswith("post"):
        from .levers import tie_signal

        low = dive.mask & (thin < 0.5 - 2 * fusion.TIE_EPS)
        sig = tie_signal(dive, (str(v.tie[0])[:-4], *v.tie[1:]))
        thin = np.where(low, thin + fusion.TIE_EPS * sig, thin).astype(np.float32)
    return spread(dive, thin, v) if v.spread else thin


def spread(dive: Dive, grid: np.ndarray, v: Variant) -> np.ndarray:
    """The variant's spread of P below the meshing level (the mesh stays the same)."""
    from scipy.ndimage import binary_dilation, gaussian_filter

    mode, sigma = v.spread
    lv = dive.level
    at = np.asarray(grid >= lv, bool)
    # no corner of a cube the surface crosses (Lewiner's marching cubes reads all 8 corners)
    near = np.asarray(binary_dilation(at, np.ones((3, 3, 3), bool)), bool)
    free = ~at & ~near & dive.mask
    g = gaussian_filter(grid.astype(np.float64), float(sigma))
    new = np.maximum(grid, g) if mode == "max" else g
    cap = np.nextafter(np.float32(lv), np.float32(0))
    return np.where(free, np.minimum(new, cap), grid).astype(np.float32)


_C = ("hilbert", "prior", "mirror", "counts")
_D = ("hilbert", "prior", "mirror")
# the default since the merge of 2026-12-15 (gate + count floor 0.35 without the prior)
BASE = Variant(count_scale=1.5, count_floor=0.5, count_floor_unexplained=0.35, prior="run")
VARIANTS: dict[str, Variant] = {
    "as_run": Variant(as_run=True, note="the run's own fused grid"),
    "base": BASE,
    "psym_max": replace(BASE, prior_sym="max"),
    "psym_mean": replace(BASE, prior_sym="mean"),
    "fsym": replace(BASE, fused_sym="unseen"),
    "base_s2": replace(BASE, count_scale=2.0),
    "fs35": replace(BASE, floor_seen=0.35),
    "mw15": replace(BASE, mirror_weight=1.5, mirror_weight_free=1.5),
    "mw2": replace(BASE, mirror_weight=2.0, mirror_weight_free=2.0),
    "mw3": replace(BASE, mirror_weight=3.0, mirror_weight_free=3.0),
    "mw25": replace(BASE, mirror_weight=2.5, mirror_weight_free=2.5),
    "mw3_f6": replace(BASE, mirror_weight=3.0, mirror_weight_free=6.0),
    "mw3_f1": replace(BASE, mirror_weight=3.0),  # pipelines/unseen-mirror.toml
    "mw4": replace(BASE, mirror_weight=4.0, mirror_weight_free=4.0),
    "mw2_sp": replace(BASE, mirror_weight=2.0, mirror_weight_free=2.0, spread=("max", 1.0)),
    "mw3_sp": replace(BASE, mirror_weight=3.0, mirror_weight_free=3.0, spread=("max", 1.0)),
    "mw2_spr": replace(BASE, mirror_weight=2.0, mirror_weight_free=2.0, spread=("repl", 1.0)),
    "sp_max10": replace(BASE, spread=("max", 1.0)),
    "sp_max15": replace(BASE, spread=("max", 1.5)),
    "sp_repl10": replace(BASE, spread=("repl", 1.0)),
    "veto_s3": replace(BASE, count_floor=0.05, count_floor_unexplained=0.05, count_scale=3.0),
    "veto20_s3": replace(BASE, count_floor=0.2, count_floor_unexplained=0.2, count_scale=3.0),
    "veto20_s2": replace(BASE, count_floor=0.2, count_floor_unexplained=0.2, count_scale=2.0),
    "veto_s3_h": replace(
        BASE,
        count_floor=0.05,
        count_floor_unexplained=0.05,
        count_scale=3.0,
        experts=("counts", "hilbert", "mirror"),
    ),  # fmt: skip
    "ls25_3": replace(BASE, local_scale=(0.25, 3, 1.5, 3.0)),
    "ls25_5": replace(BASE, local_scale=(0.25, 5, 1.5, 3.0)),
    "ls50_3": replace(BASE, local_scale=(0.5, 3, 1.5, 3.0)),
    "ls50_5": replace(BASE, local_scale=(0.5, 5, 1.5, 3.0)),
    "ls15_5": replace(BASE, local_scale=(0.15, 5, 1.5, 3.0)),
    "c_only_s3_none": replace(BASE, experts=("counts",), count_scale=3.0, ridge="none"),
    "c_only_s3": replace(BASE, experts=("counts",), count_scale=3.0),
    "c_only_s15": replace(BASE, experts=("counts",)),
    "c_h": replace(BASE, experts=("counts", "hilbert")),
    "c_p": replace(BASE, experts=("counts", "prior")),
    "c_m": replace(BASE, experts=("counts", "mirror")),
    "c_h_m": replace(BASE, experts=("counts", "hilbert", "mirror")),
    "fs20": replace(BASE, floor_seen=0.2),
    "fs35_s2": replace(BASE, floor_seen=0.35, count_scale=2.0),
    "fs20_s2": replace(BASE, floor_seen=0.2, count_scale=2.0),
    "base_s3": replace(BASE, count_scale=3.0),
    "base_rs1": replace(BASE, ridge_sigma=1.0),
    "base_rs15": replace(BASE, ridge_sigma=1.5),
    "default": Variant(rule="poe_x_prior", experts=_D, ridge="none", note="poe_x_prior (as run)"),
    "default_gate": Variant(rule="poe_x_prior", experts=_D, ridge="none", prior="gate"),
    "default_ridge": Variant(rule="poe_x_prior", experts=_D, ridge="all"),
    "default_ridge_seen": Variant(rule="poe_x_prior", experts=_D, ridge="seen"),
    "counts_none": Variant(ridge="none"),
    "counts_ridge": Variant(note="pipelines/counts.toml"),
    "counts_ridge_gate": Variant(prior="gate"),
    "counts_ridge_seen": Variant(ridge="seen"),
    "counts_ridge_seen_gate": Variant(ridge="seen", prior="gate"),
    "counts_s2_ridge": Variant(count_scale=2.0),
    "counts_s2_ridge_seen": Variant(count_scale=2.0, ridge="seen"),
    "counts_s2_ridge_seen_gate": Variant(count_scale=2.0, ridge="seen", prior="gate"),
    "counts_w05_ridge_seen": Variant(rule="weighted", count_weight=0.5, ridge="seen"),
    "counts_w2_ridge_seen": Variant(rule="weighted", count_weight=2.0, ridge="seen"),
    "counts_w05_ridge": Variant(rule="weighted", count_weight=0.5),
    "counts_w2_ridge": Variant(rule="weighted", count_weight=2.0),
    "counts_noprior_ridge": Variant(prior="0"),
    "counts_noprior_ridge_seen": Variant(prior="0", ridge="seen"),
    "counts_mirror_unseen_ridge_seen": Variant(mirror="unseen", ridge="seen"),
    "ch_none": Variant(ridge="none", counts_unseen="hfree"),
    "ch_ridge": Variant(counts_unseen="hfree"),
    "cf05_ridge": Variant(count_floor=0.05),
    "cf20_ridge": Variant(count_floor=0.2),
    "cf35_ridge": Variant(count_floor=0.35),
    "cf50_ridge": Variant(count_floor=0.5),
    "cf20_none": Variant(count_floor=0.2, ridge="none"),
    "cn1_ridge": Variant(count_reach=1),
    "cn2_ridge": Variant(count_reach=2),
    "cn3_ridge": Variant(count_reach=3),
    "cn2_none": Variant(count_reach=2, ridge="none"),
    "cn2_ridge_gate": Variant(count_reach=2, prior="gate"),
    "cn2_s2_ridge": Variant(count_reach=2, count_scale=2.0),
    "counts_s2_ridge_gate": Variant(count_scale=2.0, prior="gate"),
    "counts_s15_ridge": Variant(count_scale=1.5),
    "cn2_s2_ridge_gate": Variant(count_reach=2, count_scale=2.0, prior="gate"),
    "cf50_s2_ridge": Variant(count_floor=0.5, count_scale=2.0),
    "cf50_ridge_gate": Variant(count_floor=0.5, prior="gate"),
    "cf20_s15_ridge_gate": Variant(count_floor=0.2, count_scale=1.5, prior="gate"),
    "cf20_s20_ridge_gate": Variant(count_floor=0.2, count_scale=2.0, prior="gate"),
    "cf35_s15_ridge_gate": Variant(count_floor=0.35, count_scale=1.5, prior="gate"),
    "cf35_s20_ridge_gate": Variant(count_floor=0.35, count_scale=2.0, prior="gate"),
    "cf50_s15_ridge_gate": Variant(count_floor=0.5, count_scale=1.5, prior="gate"),
    "cf50_s20_ridge_gate": Variant(count_floor=0.5, count_scale=2.0, prior="gate"),
    "cf35_ridge_gate": Variant(count_floor=0.35, prior="gate"),
    "cf20_ridge_gate": Variant(count_floor=0.2, prior="gate"),
    "counts_s15_ridge_gate": Variant(count_scale=1.5, prior="gate"),
    "counts_s15_none_gate": Variant(count_scale=1.5, prior="gate", ridge="none"),
    "cf20_s15_ridge": Variant(count_floor=0.2, count_scale=1.5),
    "cf35_s15_ridge": Variant(count_floor=0.35, count_scale=1.5),
    "cf50_s15_ridge": Variant(count_floor=0.5, count_scale=1.5),
    "cf35_s15_none_gate": Variant(count_floor=0.35, count_scale=1.5, prior="gate", ridge="none"),
    "cf50_s15_none_gate": Variant(count_floor=0.5, count_scale=1.5, prior="gate", ridge="none"),
    "cf50_s15_ridge_seen_gate": Variant(
        count_floor=0.5, count_scale=1.5, prior="gate", ridge="seen"
    ),
    "cf50_s15_mirror_unseen_gate": Variant(
        count_floor=0.5, count_scale=1.5, prior="gate", mirror="unseen"
    ),
    "cf50_s15_noprior_ridge": Variant(count_floor=0.5, count_scale=1.5, prior="0"),
    "cu_none": Variant(ridge="none", counts_unseen="unknown"),
    "cu_ridge": Variant(counts_unseen="unknown"),
    "cu_ridge_seen": Variant(ridge="seen", counts_unseen="unknown"),
    "cu_ridge_seen_gate": Variant(ridge="seen", counts_unseen="unknown", prior="gate"),
    "cu_ridge_gate": Variant(counts_unseen="unknown", prior="gate"),
    "cu_s2_ridge_seen": Variant(count_scale=2.0, ridge="seen", counts_unseen="unknown"),
    "cu_s2_ridge": Variant(count_scale=2.0, counts_unseen="unknown"),
    "cu_w2_ridge_seen": Variant(
        rule="weighted", count_weight=2.0, ridge="seen", counts_unseen="unknown"
    ),
    "cu_w2_ridge": Variant(rule="weighted", count_weight=2.0, counts_unseen="unknown"),
}


def mirrored(dive: Dive, grid: np.ndarray, fill: float = 0.5) -> np.ndarray:
    """`grid` at the mirror image of every cell centre of the crop (trilinear; `fill` where the
    image falls outside the crop)."""
    from scipy.ndimage import map_coordinates

    assert dive.M is not None
    spec = dive.spec
    c = spec.centres()
    src = c @ dive.M[:3, :3].T + dive.M[:3, 3]
    idx = (src - np.asarray(spec.origin)) / spec.resolution
    out = map_coordinates(np.asarray(grid, np.float32), idx.T, order=1, mode="constant", cval=fill)
    return out.reshape(spec.shape).astype(np.float32)
