"""The Hilbert map's section (hfrecon.mapping.hilbert): its kernel, free samples, optimiser,
read-out and the hit gates (all off but the seed's SGD). Every default lives in hfrecon.config."""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from hfrecon.config.fields import Bool, Float, Int, Matrix3, Size3
from hfrecon.config.sections import Section


class HilbertConfig(Section):
    length_scale: Size3 = Field(
        default=(0.15, 0.15, 0.15), description="RBF length scales l, m; L = diag(l^2)."
    )
    length_scale_full: Matrix3 | None = Field(
        default=None,
        description="Full 3x3 length-scale matrix L, m^2; overrides length_scale if given.",
    )
    neighbours: Int = Field(
        default=27, ge=1, description="k nearest anchors that contribute; >= 27 = all within reach."
    )
    neighbour_search: Literal["hash", "kdtree"] = Field(
        default="hash", description="Anchor look-up: lattice hash (O(1)) or KD-tree."
    )
    anchor_spacing: Float = Field(
        default=0.1,
        gt=0,
        description="Anchors closer than this are merged, m (tied to the length scale).",
    )
    free_per_metre: Float = Field(default=1.0, ge=0, description="Free samples per metre of ray.")
    free_per_ray: Int = Field(default=0, ge=0, description="Free samples per ray; used when > 0.")
    free_margin: Float = Field(
        default=1.0, ge=0, description="Free samples stop this short of the hit, m."
    )
    free_margin_range: Float = Field(
        default=0.0, ge=0, description="Extra stop short of the hit per m of range (noise), m/m."
    )
    free_cone_deg: Float = Field(
        default=0.0, ge=0, lt=45, description="Free samples spread off the ray (std), deg."
    )
    free_window: Float = Field(
        default=3.0,
        ge=0,
        description="Free samples only this far before the stop, m; 0 = whole ray.",
    )
    sparse_free_anchors: Bool = Field(
        default=True,
        description="Free samples add an anchor only where none is in the 27 cells around.",
    )
    feature_norm: Literal["none", "sum"] = Field(
        default="none",
        description="Feature normalisation: none, or divide by the kernel sum when > 1.",
    )
    learning_rate: Float = Field(default=0.5, gt=0, description="SGD learning rate eta.")
    preconditioner: Literal["identity", "adagrad"] = Field(
        default="identity",
        description="Preconditioner A_i of the SGD step (the seed uses identity).",
    )
    regulariser: Literal["l2", "elastic_net"] = Field(default="l2", description="Weight penalty.")
    reg_lambda: Float = Field(default=1e-4, ge=0, description="Regularisation constant lambda.")
    l1_ratio: Float = Field(
        default=0.5, ge=0, le=1, description="Elastic-net share of the L1 term."
    )
    epochs: Int = Field(default=1, ge=1, description="Passes over each frame's dataset.")
    minibatch: Int = Field(default=1024, ge=1, description="SGD minibatch size.")
    anchor_prior: Float = Field(
        default=0.0, le=0, description="Weight a new anchor starts at (log-odds); 0 = seed's."
    )
    readout: Literal["logit", "evidence"] = Field(
        default="logit",
        description="P from w.phi: logit = sigmoid; evidence = weak hits just above 0.5.",
    )
    weak_band: Float = Field(
        default=0.02, gt=0, lt=0.5, description="Evidence readout: weak hits in (0.5, 0.5+band)."
    )
    temperature: Float = Field(
        default=4.0,
        gt=0,
        description="Readout temperature T: P from w.phi / T (a calibration; 1 = the seed's). "
        "The fusion reads it untempered through fusion.hilbert_weight = T (the mirror: itself).",
    )
    seabed_free_per_hit: Float = Field(
        default=1.0, ge=0, le=16, description="Free samples below each seabed hit; 0 = off."
    )
    seabed_free_cut: Float = Field(
        default=0.15, ge=0, description="They start this far below the seabed, m."
    )
    seabed_free_depth: Float = Field(
        default=0.6, gt=0, description="They span this far down from the cut, m."
    )
    seabed_free_band: Float = Field(
        default=0.5, gt=0, description="Hits this near the seabed estimate are seabed hits, m."
    )
    seabed_free_above: Float = Field(
        default=0.0, ge=0, description="Free on seabed rays' margin above this, m; 0 = off."
    )
    seabed_free_tile: Float = Field(
        default=1.0, ge=0, description="Seabed height per tile of this side, m; 0 = one plane."
    )
    seabed_free_clear: Float = Field(
        default=0.0, ge=0, le=1, description="Skip tiles near this share of raised hits; 0 = off."
    )
    hit_gate: Float = Field(
        default=0.0,
        ge=0,
        le=100,
        description="Hit steps scaled by min(1, cell hits / this); 0 = off.",
    )
    optimiser: Literal["sgd", "bayes", "bayes_moderated"] = Field(
        default="bayes",
        description="Weight updates: SGD, or bayes = diagonal-Laplace Newton steps "
        "(mapping/_bayes.py); bayes_moderated also reads P through the predictive variance.",
    )
    bayes_prior: Float = Field(
        default=1.5, gt=0, description="bayes: a new anchor's weight precision (1 / variance)."
    )
    hit_ratio: Float = Field(
        default=0.0,
        ge=0,
        le=1,
        description="Hit steps scaled by clip(h / (h + passes) / this, floor, 1) of their cell "
        "(mapping/hit_ratio.py); 0 = off.",
    )
    hit_ratio_floor: Float = Field(default=0.1, ge=0, le=1, description="hit_ratio: least scale.")
    hit_ratio_stop: Float = Field(
        default=0.3, ge=0, description="hit_ratio: rays pass cells up to this short of the hit, m."
    )
    hit_ratio_window: Float = Field(
        default=1.0, gt=0, le=10, description="hit_ratio: passes on a ray's last this many m."
    )
    hit_ratio_free: Literal["off", "pass", "cell"] = Field(
        default="off",
        description="hit_ratio: free samples at each pass through a hit cell below the ratio "
        "(and below hit_ratio_count hits), or one a frame at each such cell's centre.",
    )
    hit_ratio_count: Float = Field(
        default=0.0,
        ge=0,
        le=100,
        description="hit_ratio: a cell's hits / this also lifts its scale (hit_gate's); 0 = off.",
    )
    hit_ratio_power: Float = Field(
        default=1.0, gt=0, le=16, description="hit_ratio: the scale is (r / hit_ratio) ** this."
    )
    hit_ratio_seen: Float = Field(
        default=0.0,
        ge=0,
        le=1e4,
        description="hit_ratio_count's K grows from 1 to K as hits + passes of the cell reach "
        "this; 0: K throughout.",
    )
    hit_support: Float = Field(
        default=0.5,
        ge=0,
        le=1000,
        description="Hit steps scaled by clip(other hits in the 27 cells around / this, floor, 1) "
        "(mapping/hit_support.py); 0 = off.",
    )
    hit_support_floor: Float = Field(
        default=0.0, ge=0, le=1, description="hit_support: least scale."
    )
    hit_support_cell: Float = Field(
        default=0.2, ge=0, le=10, description="hit_support: the cells' side, m; 0 = anchor_spacing."
    )
    hit_support_peak: Int = Field(
        default=1,
        ge=0,
        le=5,
        description="hit_support's peak form: scale clip(h / (hit_support * the most hits of a "
        "cell within this many cells), floor, 1); 0 = the neighbour-sum form.",
    )
