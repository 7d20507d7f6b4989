"""Fusion of occupancy experts (seed section 3.3). A rule maps named expert probabilities of the
same cells to one fused probability; inside the target box the configured experts are fused,
outside it the Hilbert map stands alone (the prior knows nothing about the rest of the scene)."""

from __future__ import annotations

from collections.abc import Callable
from functools import partial
from typing import Literal, get_args

import numpy as np

from hfrecon import expert_calibration, fusion_memo, tie_order
from hfrecon.errors import ConfigError
from hfrecon.fusion_floor import prior_out_inputs
from hfrecon.fusion_mirror import local_unseen_mirror as local_unseen_mirror  # re-exported
from hfrecon.fusion_mirror import sheet_mirror
from hfrecon.fusion_mirror import unseen_mirror as unseen_mirror
from hfrecon.tie_order import TIE_EPS as TIE_EPS  # re-exported: the tie order's constants
from hfrecon.tie_order import TIE_KEEP as TIE_KEEP

# the registry's names as types, so the config validates them (tests keep them equal to RULES)
RuleName = Literal["product", "poe", "poe_x_prior", "counts_x_fused"]
ExpertName = Literal["hilbert", "prior", "mirror", "counts"]
EXPERTS: tuple[str, ...] = get_args(ExpertName)
_EPS = 1e-12
_LOGIT_EPS = 1e-3  # the count expert's log-odds are clipped at +-6.9 (no hit: P_c = 0)

Rule = Callable[[dict[str, np.ndarray]], np.ndarray]


def _values(experts: dict[str, np.ndarray]) -> list[np.ndarray]:
    if not experts:
        raise ValueError("a fusion rule needs at least one expert")
    return list(experts.values())


def product(experts: dict[str, np.ndarray]) -> np.ndarray:
    """The seed's Hadamard product: P(o=1) = prod_i P_i(x) (joint of conditionally independent
    occupancy events, seed eq. in 3.3)."""
    first, *rest = _values(experts)
    out = first.astype(np.float64)
    for p in rest:
        out = out * p
    return out


def poe(experts: dict[str, np.ndarray]) -> np.ndarray:
    """Normalised product of experts: prod p_i / (prod p_i + prod (1 - p_i)), i.e. the sum of
    the experts' log-odds; an expert at 0.5 (unknown) leaves the others unchanged."""
    first, *rest = (np.clip(p.astype(np.float64), _EPS, 1.0 - _EPS) for p in _values(experts))
    occ, free = first, 1.0 - first
    for p in rest:
        occ = occ * p
        free = free * (1.0 - p)
    return occ / (occ + free)


def poe_x_prior(experts: dict[str, np.ndarray]) -> np.ndarray:
    """Observations first, the shape prior as a mask (issue 9): the observation experts (Hilbert
    map, mirror expert; 0.5 = no information) are combined by `poe`, so the mirror can fill the
    unseen side, and the result is multiplied by the prior's P_g as in the seed's product, which
    removes what lies outside the predicted shape. Without a mirror it is the seed's product,
    without a prior `poe`. Best F-score and ROC-AUC on both sample logs (see issue-9 note)."""
    observed = {k: v for k, v in experts.items() if k != "prior"}
    if "prior" not in experts:
        return poe(observed)
    p = experts["prior"].astype(np.float64)
    return poe(observed) * p if observed else p


def counts_x_fused_floor(
    experts: dict[str, np.ndarray],
    *,
    count_floor: float,
    mirror_weight: float = 1.0,
    free_floor: float = 0.0,
    free_temper: float = 1.0,
    free_temper_power: float = 1.0,
    free_temper_occupied: bool = False,
) -> np.ndarray:
    """Issue 16: the hit-count expert places the surface, the other experts rank the rest:
    logit P = logit max(P_c, count_floor) + logit poe_x_prior(others), P_c from `count_expert`.
    Counting hits gives a thin, well-placed surface but ranks cells badly alone; the sum keeps
    the counts' level set where the fused map is unsure and its order where the counts tie.
    `count_floor` (`fusion.count_floor`) bounds what a cell without hits costs (the clip 1e-3:
    -6.9, erasing the never-seen side's completions; 0.5 lets the counts only add).
    `mirror_weight` (`fusion.mirror_weight_unseen`): `unseen_mirror` first. With a "free"
    entry (e = exp(-passes / k) per cell, `counts.PassTally.free`), the floor of
    a cell falls from `count_floor` towards `free_floor` as e falls: a cell many rays crossed
    without a return (and so without hits) is free, not unknown (issue 16, fourth pass); with
    `free_temper` t < 1 the others' log-odds are scaled by t + (1 - t) e ** `free_temper_power`:
    where rays crossed a cell the counts are the measurement, the others' halo weighs less
    (`free_temper_occupied`: only where their log-odds > 0). No counts: `poe_x_prior`."""
    experts = unseen_mirror(experts, mirror_weight)
    free = experts.get("free")
    others = {k: v for k, v in experts.items() if k not in ("counts", "free")}
    if "counts" not in experts:
        return poe_x_prior(others)
    if free is not None and count_floor > free_floor:
        e = np.asarray(free, np.float64)
        cell = np.maximum(free_floor + (count_floor - free_floor) * e, _LOGIT_EPS)
        c = np.clip(np.maximum(experts["counts"].astype(np.float64), cell), _LOGIT_EPS,
                    1.0 - _LOGIT_EPS)  # fmt: skip
    else:
        lo = max(float(count_floor), _LOGIT_EPS)
        c = np.clip(experts["counts"].astype(np.float64), lo, 1.0 - _LOGIT_EPS)
    if not others:
        return c
    f = np.clip(poe_x_prior(others), _LOGIT_EPS, 1.0 - _LOGIT_EPS)
    lf = np.log(f / (1.0 - f))
    if free is not None and free_temper < 1.0:
        free = np.asarray(free, np.float64)
        if free_temper_occupied:  # x 1 elsewhere: only the cells called occupied change
            pos = lf > 0
            lf[pos] *= free_temper + (1.0 - free_temper) * free[pos] ** float(free_temper_power)
        else:
            lf = lf * (free_temper + (1.0 - free_temper) * free ** float(free_temper_power))
    z = np.log(c / (1.0 - c)) + lf
    return 1.0 / (1.0 + np.exp(-z))


def counts_x_fused_nohit(experts: dict[str, np.ndarray], *, mirror_weight_nohit: float,
                         mirror_weight: float = 1.0, **floor) -> np.ndarray:  # fmt: skip
    """`counts_x_fused_floor` with the unseen mirror weight `mirror_weight_nohit` in the cells
    without a (mirrored) hit (per cell: `unseen_mirror`'s `nohit`; issue 17, heldout-19): a noisy
    dive's mirrored shell is fatter than its mirrored hits and, weighted, outranks the seen side."""
    experts = unseen_mirror(experts, mirror_weight, mirror_weight_nohit)
    return counts_x_fused_floor(experts, mirror_weight=1.0, **floor)


def counts_x_fused(experts: dict[str, np.ndarray]) -> np.ndarray:
    """`counts_x_fused_floor` without a floor (P_c only clipped at 1e-3), the registry's rule."""
    return counts_x_fused_floor(experts, count_floor=0.0)


def count_expert(hits: np.ndarray, scale: float) -> np.ndarray:
    """The hit-count expert P_c = 1 - exp(-hits / scale), float32 (`fusion.count_scale`)."""
    if not scale > 0:
        raise ConfigError(f"fusion.count_scale must be > 0, got {scale}")
    hits = np.asarray(hits)
    out, some = np.zeros(hits.shape, np.float32), hits != 0  # no hit: 1 - exp(-0) = 0 exactly
    out[some] = 1.0 - np.exp(-hits[some].astype(np.float64) / scale)
    return out


_PER_CELL = (product, poe, poe_x_prior, counts_x_fused, counts_x_fused_floor, counts_x_fused_nohit)
RULES: dict[RuleName, Rule] = {
    "product": product,
    "poe": poe,
    "poe_x_prior": poe_x_prior,
    "counts_x_fused": counts_x_fused,
}


def get_rule(name: RuleName) -> Rule:
    """The fusion rule called `name`; ConfigError listing the valid names otherwise."""
    if name not in RULES:
        valid = ", ".join(sorted(RULES))
        raise ConfigError(f"fusion.rule {name!r} is unknown; valid rules: {valid}")
    return RULES[name]


def make_rule(name: RuleName, *, count_floor: float, mirror_weight: float = 1.0,
              free_floor: float = 0.0, free_temper: float = 1.0, free_temper_power: float = 1.0,
              free_temper_occupied: bool = False, mirror_weight_nohit: float | None = None,
              ) -> Rule:  # fmt: skip
    """The rule called `name` with its parameters (`fusion.count_floor`,
    `fusion.mirror_weight_unseen`, `fusion.free_pass_floor`, `fusion.free_pass_temper` (and its
    power) for `counts_x_fused`; a floor of 0 and weights of 1 give the registry's function;
    a `mirror_weight_nohit` other than `mirror_weight`: `counts_x_fused_nohit`)."""
    rule = get_rule(name)
    kw = dict(count_floor=count_floor, mirror_weight=mirror_weight, free_floor=free_floor,
              free_temper=free_temper, free_temper_power=free_temper_power,
              free_temper_occupied=free_temper_occupied)  # fmt: skip
    if rule is counts_x_fused and mirror_weight_nohit not in (None, mirror_weight):
        return partial(counts_x_fused_nohit, mirror_weight_nohit=float(mirror_weight_nohit), **kw)
    if rule is counts_x_fused and (count_floor > 0 or free_floor > 0 or
                                   1.0 != mirror_weight or 1.0 != free_temper):  # fmt: skip
        return partial(counts_x_fused_floor, **kw)
    return rule


def takes_free(rule: Rule) -> bool:
    """Whether `rule` reads a "free" grid (`counts_x_fused` and its parametrised forms)."""
    if isinstance(rule, SpatialRule):
        rule = rule.rule
    if isinstance(rule, PriorWeightedFloor):
        return True
    return rule is counts_x_fused or (
        isinstance(rule, partial) and rule.func in (counts_x_fused_floor, counts_x_fused_nohit)
    )


class PriorWeightedFloor:
    """`counts_x_fused` whose count floor (and unseen mirror weights: `mirror_without`,
    `nohit_without`) follows the prior's fusion weight w (issue 17's gate): floor = without_prior
    + w (with_prior - without_prior): where the gate leaves the prior out (a ship, a box) only
    the counts trim the Hilbert map's noisy shell (docs/fusion.md: non-aircraft dives F +0.04).
    `floor_zero`: the count floor at w = 0 only (None: `without_prior`; issue 17, floor-21)."""

    def __init__(self, *, with_prior: float, without_prior: float, mirror_weight: float = 1.0,
                 free_floor: float = 0.0, free_temper: float = 1.0, free_temper_power: float = 1.0,
                 free_temper_occupied: bool = False, mirror_without: float | None = None,
                 nohit_without: float | None = None, floor_zero: float | None = None,
                 ):  # fmt: skip
        self.with_prior, self.without_prior = float(with_prior), float(without_prior)
        self.floor_zero = floor_zero
        self.mirror_weight, self.free_floor = float(mirror_weight), float(free_floor)
        self.mirror_without = self.mirror_weight if mirror_without is None else mirror_without
        self.free_temper, self.free_temper_power = float(free_temper), float(free_temper_power)
        self.free_temper_occupied, self.nohit_without = bool(free_temper_occupied), nohit_without

    def for_prior_weight(self, weight: float) -> Rule:
        floor = self.without_prior + weight * (self.with_prior - self.without_prior)
        mirror = self.mirror_without + weight * (self.mirror_weight - self.mirror_without)
        n = self.nohit_without  # None: as the hit cells' weight
        nohit = None if n is None else n + weight * (self.mirror_weight - n)
        if self.floor_zero is not None and weight == 0.0:
            floor = float(self.floor_zero)
        return make_rule("counts_x_fused", count_floor=floor, mirror_weight=mirror,
                         free_floor=self.free_floor, free_temper=self.free_temper,
                         free_temper_power=self.free_temper_power, mirror_weight_nohit=nohit,
                         free_temper_occupied=self.free_temper_occupied)  # fmt: skip

    def __call__(self, experts: dict[str, np.ndarray]) -> np.ndarray:
        return self.for_prior_weight(1.0)(experts)


def tie_break(fused: np.ndarray, counts: np.ndarray, mask: np.ndarray, length: float) -> np.ndarray:
    """Issue 16: an order for the cells no expert has information on. Where the gate leaves the
    prior out (a ship, a box) a third to two thirds of the target box's cells tie at the count
    floor (P_h and P_m unknown, no hit), a quarter of the true surface among them. Inside `mask`,
    a cell below 0.5 farther than TIE_KEEP cell from every cell above 0.5 gets
    P (1 - TIE_EPS (1 - s)), s = (exp(-d_hit / length) + 1 - exp(-d_box / length)) / 2: d_hit the
    distance (cells) to the nearest cell with a (mirrored) hit (P_c > 0), d_box the depth inside
    the target box (distance to the nearest cell outside `mask`): near the measured surface and
    deep in the a-priori box first. Applied after `meshing.ridge_thin` (`order_ties`); the cells
    within TIE_KEEP of a cell above 0.5 keep their P exactly, so the mesh is the same, bit for
    bit, and only the ROC-AUC changes. No hit in the box: unchanged."""
    return tie_order.apply(fused, tie_order.parts_of(counts, mask, length))


class SpatialRule:
    """A rule with the steps `fuse` does on the whole grid: the mirror's weight on the unseen
    side only where the mirror knows more (`fusion.mirror_weight_reach`, `local_unseen_mirror`;
    the inner rule then has weight 1), and, after the ridge, the `tie_break` of the grid
    (`fusion.tie_break_cells`, `order_ties`); `sheet`: the hit-less cells on the mirrored
    hits' sheet take the hit cells' unseen weight (`fusion.mirror_nohit_sheet`, `_sheet_factor`);
    at weight 0 (`fusion_floor.prior_out_inputs`) `unpassed` and `sheet_floor` (fusion.*)."""

    def __init__(self, rule: Rule, *, tie: float = 0.0, mirror_weight: float = 1.0,
                 mirror_reach: int = 0, sheet: bool = False, unpassed: bool = False,
                 sheet_floor: float | None = None):  # fmt: skip
        self.rule, self.tie, self.sheet, self.unpassed = rule, float(tie), bool(sheet), unpassed
        self.mirror_weight, self.mirror_reach = float(mirror_weight), int(mirror_reach)
        self.sheet_floor = sheet_floor

    def __call__(self, experts: dict[str, np.ndarray]) -> np.ndarray:
        return self.rule(experts)


def rule_from_config(cfg) -> Rule:
    """The rule of a FusionConfig (`rule`, `count_floor*`, `mirror_weight_*`, `free_pass_*`,
    `tie_break_cells`)."""
    w = float(getattr(cfg, "mirror_weight_unseen", 1.0))
    reach = int(getattr(cfg, "mirror_weight_reach", 0))
    tie = float(getattr(cfg, "tie_break_cells", 0.0))
    tally = float(getattr(cfg, "free_pass_cells", 0.0)) > 0
    free = float(getattr(cfg, "free_pass_floor", 0.0)) if tally else 0.0
    temper = float(getattr(cfg, "free_pass_temper", 1.0)) if tally else 1.0
    cells = float(getattr(cfg, "free_pass_temper_cells", 0.0))  # 0: free_pass_cells's e itself
    power = float(cfg.free_pass_cells) / cells if tally and cells > 0 else 1.0  # e ** power
    occ = bool(getattr(cfg, "free_pass_temper_occupied", False))
    spatial = w != 1.0 and reach > 0  # the weight moves to fuse, the rule keeps 1
    w_rule = 1.0 if spatial else w
    rule = make_rule(cfg.rule, count_floor=cfg.count_floor, mirror_weight=w_rule, free_floor=free,
                     free_temper=temper, free_temper_power=power,
                     free_temper_occupied=occ)  # fmt: skip
    w_out = None if spatial else getattr(cfg, "mirror_weight_unseen_unexplained", None)
    nohit = None if spatial else getattr(cfg, "mirror_weight_unseen_nohit_unexplained", None)
    zero = getattr(cfg, "count_floor_prior_out", None)  # the floor at weight 0 only
    other = cfg.count_floor_unexplained != cfg.count_floor or nohit is not None or zero is not None
    if get_rule(cfg.rule) is counts_x_fused and (other or w_out not in (None, w_rule)):
        rule = PriorWeightedFloor(with_prior=cfg.count_floor,
                                  without_prior=cfg.count_floor_unexplained, mirror_weight=w_rule,
                                  free_floor=free, free_temper=temper, free_temper_power=power,
                                  free_temper_occupied=occ, mirror_without=w_out,
                                  nohit_without=nohit, floor_zero=zero)  # fmt: skip
    if get_rule(cfg.rule) is not counts_x_fused:
        tie = 0.0  # the other rules (the seed's, poe_x_prior, ...) stay as they were
    sheet = bool(getattr(cfg, "mirror_nohit_sheet", False)) and isinstance(rule, PriorWeightedFloor)
    unpassed = tally and isinstance(rule, PriorWeightedFloor)  # free_pass_unseen_unexplained:
    unpassed = bool(unpassed and not getattr(cfg, "free_pass_unseen_unexplained", True))
    sf = getattr(cfg, "count_floor_sheet", None) if isinstance(rule, PriorWeightedFloor) else None
    if spatial or tie > 0 or sheet or unpassed or sf is not None:
        rule = SpatialRule(rule, tie=tie, mirror_weight=w if spatial else 1.0, mirror_reach=reach,
                           sheet=sheet, unpassed=unpassed, sheet_floor=sf)  # fmt: skip
    return expert_calibration.wrap(rule, cfg)  # fusion.hilbert_weight, mirror_weight, blur


def check_experts(names: list[str]) -> list[str]:
    """Validate `fusion.experts`: known names, no duplicates, at least one."""
    if not names:
        raise ConfigError(f"fusion.experts is empty; choose from {', '.join(EXPERTS)}")
    bad = [n for n in names if n not in EXPERTS]
    if bad:
        raise ConfigError(
            f"fusion.experts: unknown expert(s) {', '.join(bad)}; valid: {', '.join(EXPERTS)}"
        )
    if len(set(names)) != len(names):
        raise ConfigError(f"fusion.experts lists an expert twice: {names}")
    return list(names)


def temper_prior(prior: np.ndarray, rule: Rule, weight: float) -> np.ndarray:
    """The prior expert tempered by `weight` in (0, 1), the way `rule` uses it: sigmoid(w logit
    P_g) in `poe`, P_g ** w where it is a factor (`product`, `poe_x_prior`, `counts_x_fused`):
    w = 1 is the prior as it is, w -> 0 the prior left out (a tempered PoE exponent)."""
    p = np.clip(np.asarray(prior, np.float64), _EPS, 1.0 - _EPS)
    if rule is poe:
        z = weight * np.log(p / (1.0 - p))
        return 1.0 / (1.0 + np.exp(-z))
    return p**weight


def _sheet_factor(rule: Rule, prior_weight: float) -> float:
    """A `SpatialRule` with `sheet` and the prior left out (`prior_weight` 0; in, even in part,
    its completion is the prior's: c337-port-far-high F -0.0009 at 0.61): its inner rule's unseen
    mirror weight in the cells with a hit over the one without (1: none, or the two equal)."""
    rule = expert_calibration.inner(rule)
    if not (isinstance(rule, SpatialRule) and rule.sheet) or prior_weight > 0.0:
        return 1.0
    inner = rule.rule
    if isinstance(inner, PriorWeightedFloor):
        inner = inner.for_prior_weight(prior_weight)
    if isinstance(inner, partial) and inner.func is counts_x_fused_nohit:
        return float(inner.keywords["mirror_weight"]) / float(inner.keywords["mirror_weight_nohit"])
    return 1.0


def sheeted(grids: dict[str, np.ndarray], target_mask: np.ndarray, rule: Rule, experts: list[str],
            prior_weight: float) -> dict[str, np.ndarray]:  # fmt: skip
    """`grids` with the mirror's hit sheet sharpened (`fusion.mirror_nohit_sheet`, `_sheet_factor`)
    where the rule asks for it: the first step of `fuse`, before either of its paths."""
    if (k := _sheet_factor(rule, prior_weight)) != 1.0 and {"counts", "mirror"} <= set(experts):
        return dict(grids, mirror=sheet_mirror(grids, target_mask, k))
    return grids


def fuse(
    grids: dict[str, np.ndarray],
    target_mask: np.ndarray,
    rule: Rule,
    experts: list[str],
    *,
    prior_weight: float,
    free: np.ndarray | None = None,
) -> np.ndarray:
    """Fused (nx, ny, nz) float32 grid: `rule` over the `experts` present in `grids` inside
    `target_mask` (a prior not run yet is left out, not guessed), the Hilbert grid outside.
    `prior_weight` in [0, 1] (the gate's) tempers the prior (`temper_prior`; 1: as it is); a
    `SpatialRule`'s mirror weight first; `free` (`counts.PassTally.free`) goes to a counts rule."""
    if not 0.0 <= prior_weight <= 1.0:
        raise ConfigError(f"the prior's fusion weight must be in [0, 1], got {prior_weight}")
    from hfrecon.fuse_kernels import fuse as one_pass  # the counts rules (issue 18): same bits

    grids = sheeted(grids, target_mask, rule, experts, prior_weight)
    grids, free = prior_out_inputs(grids, target_mask, rule, experts, prior_weight, free)
    if (out := one_pass(grids, target_mask, rule, experts, prior_weight, free)) is not None:
        return out  # else (other rules, a blur, a mirror reach): numpy's code below
    grids, rule = expert_calibration.unwrap(grids, target_mask, rule)  # the fusion's P_h, P_m
    if isinstance(rule, SpatialRule):
        if rule.mirror_reach > 0 and "mirror" in grids and "hilbert" in grids:
            w, reach = rule.mirror_weight, rule.mirror_reach
            grids = dict(grids, mirror=local_unseen_mirror(grids, target_mask, w, reach))
        rule = rule.rule
    if isinstance(rule, PriorWeightedFloor):
        rule = rule.for_prior_weight(prior_weight)
    fused = np.array(grids["hilbert"], dtype=np.float32)  # a copy; already in [0, 1]
    names = [n for n in experts if n in grids and not (n == "prior" and prior_weight == 0.0)]
    present = {name: grids[name][target_mask] for name in names}
    if "prior" in present and prior_weight < 1.0:
        present["prior"] = temper_prior(present["prior"], rule, prior_weight)
    if free is not None and "counts" in present and takes_free(rule):
        present["free"] = np.asarray(free)[target_mask]
    if present:  # per cell: the cells whose inputs are as last time are copied (fusion_memo)
        out = fusion_memo.apply(rule, present, target_mask, _PER_CELL)
        fused[target_mask] = np.clip(out, 0.0, 1.0)
    return fused


def order_ties(rule: Rule, grid: np.ndarray, grids: dict[str, np.ndarray], mask: np.ndarray):
    """The grid `process` writes and meshes, from the one `Mesher.surface_grid` made of `fuse`'s:
    `tie_break` when the rule asks for it (`fusion.tie_break_cells`) and the count expert is
    there, else `grid` itself."""
    rule = expert_calibration.inner(rule)
    if isinstance(rule, SpatialRule) and rule.tie > 0 and "counts" in grids:
        return tie_break(grid, grids["counts"], mask, rule.tie)
    return grid
