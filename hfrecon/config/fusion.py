"""The fusion's section: the rule, its experts and its weights (the experts' own sections:
hfrecon.config.experts). Every default lives in hfrecon.config."""

from __future__ import annotations

from pydantic import Field

from hfrecon.config.fields import Bool, Experts, Float, Int
from hfrecon.config.sections import Section
from hfrecon.fusion import RuleName


class FusionConfig(Section):
    rule: RuleName = Field(
        default="counts_x_fused", description="Fusion rule (see hfrecon.fusion.RULES)."
    )
    experts: Experts = Field(
        default=["hilbert", "prior", "mirror", "counts"],
        min_length=1,
        description="Experts fused inside the target box; only these are computed.",
    )
    prior_resolution: Float = Field(
        default=1.0,
        gt=0,
        description="Cell size P_g is evaluated at (then trilinear onto the grid), m; "
        "the flow costs ~2.5 ms a cell.",
    )
    count_scale: Float = Field(
        default=1.5, gt=0, description="Count expert P_c = 1 - exp(-hits / scale), hits + mirrored."
    )
    count_floor: Float = Field(
        default=0.5, ge=0, le=0.5, description="counts_x_fused: P_c raised to this first (0: none)."
    )
    count_floor_unexplained: Float = Field(
        default=0.35,
        ge=0,
        le=0.5,
        description="counts_x_fused: the floor where the gate leaves the prior out (by weight).",
    )
    mirror_weight_unseen: Float = Field(
        default=8.0,
        gt=0,
        description="counts_x_fused: mirror log-odds times this where P_h is unknown, P_m > 0.5.",
    )
    mirror_weight_unseen_unexplained: Float | None = Field(
        default=4.0,
        gt=0,
        description="counts_x_fused: mirror_weight_unseen where the gate leaves the prior out "
        "(by weight, as count_floor_unexplained); None: the same weight.",
    )
    mirror_weight_unseen_nohit_unexplained: Float | None = Field(
        default=1.0,  # issue 17, nineteenth session: docs/dev-notes/issue-17-heldout-19.md
        gt=0,
        description="counts_x_fused: where the gate leaves the prior out, the unseen mirror "
        "weight in cells without a (mirrored) hit (by weight, towards mirror_weight_unseen); "
        "None (or mirror_weight_unseen_unexplained's value): as in the cells with hits.",
    )
    mirror_nohit_sheet: Bool = Field(
        default=True,  # issue 17, twentieth session: docs/dev-notes/issue-17-hmfloor-20.md
        description="With the setting above, prior left out: the hit-less cells on the mirrored "
        "hits' thin sheet (fusion_mirror.hit_sheet) take the hit cells' weight; false: none.",
    )
    mirror_weight_reach: Int = Field(
        default=0,
        ge=0,
        description="mirror_weight_unseen only where, in this many cells around, P_m knows more "
        "than P_h; 0: everywhere unseen.",
    )
    tie_break_cells: Float = Field(
        default=5.0,
        ge=0,
        description="After the ridge, order cells below 0.5 by distance to hits and depth in the "
        "box (< 1e-4 of P; the mesh is the same), cells; 0: off.",
    )
    free_pass_cells: Float = Field(
        default=30.0,
        ge=0,
        description="counts_x_fused: rays through a cell without a return for its count floor to "
        "fall 1/e of the way to free_pass_floor; 0: off (no pass tally).",
    )
    free_pass_floor: Float = Field(
        default=0.05, ge=0, le=0.5, description="The count floor a cell many rays crossed falls to."
    )
    free_pass_stop: Float = Field(
        default=0.3, ge=0, description="A ray passes cells up to this short of its hit, m."
    )
    hilbert_weight: Float = Field(
        default=6.0,
        gt=0,
        description="The fusion reads the Hilbert map's log-odds times this (the untempered map's: "
        "times this / hilbert.temperature).",
    )
    mirror_weight: Float = Field(
        default=1.0, gt=0, description="The fusion reads the mirror expert's log-odds times this."
    )
    expert_blur_cells: Float = Field(
        default=0.0,
        ge=0,
        description="Gaussian blur (cells) of the Hilbert and mirror log-odds the fusion reads.",
    )
    free_pass_temper: Float = Field(
        default=0.25,
        ge=0,
        le=1,
        description="counts_x_fused: the other experts' log-odds times t + (1 - t) e, e = "
        "exp(-passes / free_pass_temper_cells) of the pass tally; 1: off.",
    )
    free_pass_temper_cells: Float = Field(
        default=10.0,
        ge=0,
        description="Rays through a cell for free_pass_temper's e to fall to 1/e; 0: "
        "free_pass_cells.",
    )
    free_pass_temper_occupied: Bool = Field(
        default=True,
        description="free_pass_temper only where the other experts call a cell occupied.",
    )
    count_floor_prior_out: Float | None = Field(  # issue 17, floor-21
        default=None, ge=0, le=0.5, description="count_floor_unexplained at weight 0; None: same."
    )
    free_pass_unseen_unexplained: Bool = Field(  # issue 17, floor-21
        default=True, description="At gate weight 0, false: no (mirrored) passes where P_h = 0.5."
    )
    count_floor_sheet: Float | None = Field(  # issue 17, floor-22
        default=None,
        ge=0,
        le=0.5,
        description="At gate weight 0, the count floor of the cells without a hit on the hits' "
        "thin sheet (hfrecon/fusion_floor.py); None: none.",
    )
