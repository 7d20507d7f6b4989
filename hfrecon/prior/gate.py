"""The prior's applicability gate: does the shape prior explain the measured target points?

The prior is an aircraft prior. Fused with a ship or a box it removes what lies outside the
aircraft it predicts (the `poe_x_prior` mask), so a target it does not explain is fused worse
than without it. The gate measures how probable the measured points are under the prior's own
completion of them, and compares that with what the prior gives its own train shapes.

Score: the per-point log-likelihood of (a fixed-size subsample of) the measured target points
(those above the seabed plane fitted to them: the box holds seabed too, which no aircraft
explains and the calibration views do not have) under the latent encoded from them, in nats
above the level of the prior's own completion that holds `prior.mass` of its mass (the HDR
level of `hfrecon.prior.calibration`: a shape with more surface, wings, has a lower density per
point; relative to its own level the score says whether the points lie ON the predicted
shape, whatever its area). Log-densities are in MODEL units (log-density of `x_model`; the metric
change of variables -3 log(L std) is the same for every point of a run and depends on the
box, so model units make runs of any size comparable). The score is a trimmed mean: the
mean of the per-point values between their `trim` and 1 - `trim` quantiles, so a few stray
hits (sonar speckle, a patch of seabed inside the box) do not decide it, while a shape most
of whose points the prior cannot place does score low.

Range: `scripts/calibrate_gate.py` scores partial views of the prior's TRAIN shapes, made as
the sonar makes them (`hfrecon.prior.partial`: ray-cast passes), and stores the quantiles of
those scores in the weights' card (`card["gate"]`). The prior gets weight 1 at or above the
`full_quantile` of the train scores, weight 0 at or below `zero_quantile`'s score minus
`zero_margin` nats, linear in between (down-weighted). It runs on every prior run, so a prior
that stops explaining a growing cloud drops out.
"""

from __future__ import annotations

import copy
from collections import OrderedDict
from dataclasses import asdict, dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from hfrecon.errors import CheckpointError

if TYPE_CHECKING:
    from hfrecon.config import DetectConfig, PriorConfig
    from hfrecon.geometry import TargetFrame

GATE_FORMAT = "hfrecon-gate/1"
MIN_SCORED = 32  # fewer points above the seabed than this: score them all
QUANTILES = (0.01, 0.02, 0.05, 0.1, 0.25, 0.5, 0.75, 0.9)


def trimmed_mean(values: np.ndarray, trim: float) -> float:
    """Mean of the values between their `trim` and 1 - `trim` quantiles."""
    v = np.sort(np.asarray(values, np.float64))
    k = int(np.floor(trim * len(v)))
    kept = v[k : len(v) - k] if len(v) - 2 * k > 0 else v
    return float(kept.mean())


def model_log_likelihood(prior, latent, points_world: np.ndarray, target: TargetFrame):
    """Per-point log-density (M,) of world points in model units (see the module note)."""
    return np.asarray(prior.log_density(latent, points_world, target), np.float64) + float(
        prior.log_scale(target)
    )


@dataclass(frozen=True)
class GateRange:
    """The calibrated range: the train views' score quantiles and the weight-0/1 bounds."""

    zero: float  # score at or below which the weight is 0
    full: float  # score at or above which the weight is 1
    quantiles: dict[str, float]
    views: int

    def weight(self, score: float) -> float:
        """1 above `full`, 0 below `zero`, linear in between."""
        if score >= self.full:
            return 1.0
        if score <= self.zero:
            return 0.0
        return float((score - self.zero) / (self.full - self.zero))


@dataclass(frozen=True)
class GateDecision:
    """One gate run: the score, the weight it gave and why."""

    decision: str  # "used", "down-weighted", "left out", "uncalibrated", "off"
    weight: float
    score: float | None  # trimmed mean log-likelihood per point, nats (model units)
    range: tuple[float, float] | None  # (zero, full) of the calibrated range
    points: int
    train_median: float | None
    draws: int | None = None  # encoder draws averaged (fewer than gate_draws: stopped early)
    # with prior.gate_shift: the score at the given box and at each lateral shift ("+0.3": the
    # box's centre 0.3 m along its y); `score` is their minimum. None: no shift scored.
    box_scores: dict[str, float] | None = None

    def as_dict(self) -> dict[str, Any]:
        """Plain values (summary.json; `box_scores` only where shifts were scored)."""
        d = asdict(self)
        d["range"] = list(self.range) if self.range is not None else None
        if d["box_scores"] is None:
            del d["box_scores"]
        return d

    def line(self) -> str:
        """One line for the table and the recording."""
        return decision_line(self.as_dict())


def decision_line(d: dict) -> str:
    """One line for the table and the recording from a decision record (`as_dict()`)."""
    head = f"prior {d['decision']} (weight {d['weight']:.2f})"
    if d.get("score") is None or d.get("range") is None:
        return head
    lo, hi = d["range"]
    med = d.get("train_median")
    tail = f", train median {med:.2f}" if med is not None else ""
    return (
        f"{head}: log-likelihood {d['score']:.2f} nats/point over its completion's mass level; "
        f"calibrated range {lo:.2f} (left out) .. {hi:.2f} (used){tail}"
    )


def gate_range(card_gate: dict, *, full_quantile: float, zero_quantile: float, zero_margin: float):
    """The weight bounds from the card's calibration record; CheckpointError when malformed."""
    try:
        if card_gate.get("format") != GATE_FORMAT:
            raise KeyError(f"format {card_gate.get('format')!r}")
        qs = {str(k): float(v) for k, v in card_gate["quantiles"].items()}
        full, zero = qs[f"{full_quantile:g}"], qs[f"{zero_quantile:g}"] - zero_margin
        views = int(card_gate["views"])
    except (KeyError, TypeError, ValueError, AttributeError) as e:
        raise CheckpointError(
            f"the prior's gate calibration (card 'gate') is unusable ({e}); recalibrate with "
            "scripts/calibrate_gate.py, or set prior.gate = false"
        ) from None
    if not (np.isfinite(full) and np.isfinite(zero)) or zero >= full:
        raise CheckpointError(f"the prior's gate range is empty ({zero} .. {full})")
    return GateRange(zero=zero, full=full, quantiles=qs, views=views)


def lateral(target: TargetFrame, d: float) -> TargetFrame:
    """`target` with its centre moved `d` m along its own y (heading and size kept)."""
    from hfrecon.geometry import TargetFrame, make_T

    T = np.asarray(target.T_world_target, np.float64)
    return TargetFrame(make_T(T[:3, :3], T[:3, 3] + T[:3, 1] * d), np.asarray(target.size))


class PriorGate:
    """Scores the measured target points under the prior and decides the prior's weight."""

    def __init__(
        self,
        *,
        enabled: bool,
        points: int,
        trim: float,
        encoder_points: int,
        range_: GateRange | None,
        draws: int = 1,
        seabed=None,
        stop_margin: float = 0.0,
        solver: str = "",
        shift: float = 0.0,
        shift_share: float | None = None,
        seabed_band=None,
    ):
        self.shift = float(shift)  # > 0: also score the box moved +-shift m along its y (min)
        self.shift_share = shift_share  # the shift at most this share of the box's length
        self.enabled, self.points, self.trim = bool(enabled), int(points), float(trim)
        self.encoder_points, self.draws = int(encoder_points), int(draws)
        self.range = range_
        self.seabed = seabed  # has above_seabed(points) -> mask; None: every point is target
        self.seabed_band = seabed_band  # has above_seabed_in(points, target) -> mask | None
        self.stop_margin = float(stop_margin)  # > 0: stop the draws once settled (0: off)
        self.solver = str(solver)  # the flow's solver for the gate's likelihoods ("": the prior's)

    @classmethod
    def from_config(
        cls, cfg: PriorConfig, card: dict | None, detect: DetectConfig | None = None
    ) -> PriorGate:
        """From the prior section, the prior's weights card (`card["gate"]`, if any) and the
        detection section (its seabed fit: the seabed inside the box is not the target)."""
        gate = (card or {}).get("gate")
        rng = None
        if cfg.gate and gate is not None:
            rng = gate_range(
                gate,
                full_quantile=cfg.gate_full_quantile,
                zero_quantile=cfg.gate_zero_quantile,
                zero_margin=cfg.gate_zero_margin,
            )
        seabed = None
        band = None
        if detect is not None:
            from hfrecon.target_detect.detector import Detector

            # a stricter inlier band than the detector's: inside the box the seabed is a small
            # share of the points, and a wide band lets a tilted plane through the target win
            seabed = replace(
                Detector.from_config(detect), seabed_threshold=cfg.gate_seabed_threshold
            )
            from hfrecon.prior.gate_seabed import BandSeabed, GateSeabed

            fit = GateSeabed(threshold=cfg.gate_seabed_threshold, max_tilt=cfg.gate_seabed_tilt,
                             iterations=detect.seabed_iterations, cut=cfg.gate_seabed_cut,
                             min_height=detect.min_height)  # fmt: skip
            if cfg.gate_seabed_tilt != 30.0 or cfg.gate_seabed_cut is not None:
                seabed = fit
            if cfg.gate_seabed_band is not None:
                band = BandSeabed(**asdict(fit), band=cfg.gate_seabed_band)
        return cls(
            enabled=cfg.gate,
            points=cfg.gate_points,
            trim=cfg.gate_trim,
            encoder_points=cfg.encoder_points,
            range_=rng,
            draws=cfg.gate_draws,
            seabed=seabed,
            stop_margin=cfg.gate_stop_margin,
            solver=cfg.gate_solver,
            shift=cfg.gate_shift,
            shift_share=cfg.gate_shift_share,
            seabed_band=band,
        )

    def flow(self, prior):
        """The prior the gate scores with: `prior` itself, or with `solver` a copy of it whose
        solvers (the likelihoods' and their completion level's) are that one, with a
        calibration cache of its own (its levels are not the P_g grid's)."""
        if not self.solver or not hasattr(prior, "occupancy_solver"):
            return prior
        view = copy.copy(prior)
        view.solver = view.occupancy_solver = self.solver
        view._cal_cache = OrderedDict()
        return view

    def target_points(self, points_world: np.ndarray, target: TargetFrame | None = None):
        """The measured points above the seabed (all of them without a seabed fit, or when
        fewer than MIN_SCORED are above it); with `seabed_band` and the box, the seabed fitted
        near the box's bottom (the whole crop's fit where none is found there)."""
        p = np.asarray(points_world, np.float64)
        if self.seabed is not None:
            up = None
            if self.seabed_band is not None and target is not None:
                up = self.seabed_band.above_seabed_in(p, target)
            if up is None:
                up = self.seabed.above_seabed(p)
            if up.sum() >= MIN_SCORED:
                p = p[up]
        return p

    def encode(self, prior, points_world: np.ndarray, target: TargetFrame, rng) -> np.ndarray:
        """The latent of up to `encoder_points` of the points (as the calibration encodes)."""
        p = np.asarray(points_world, np.float64)
        if len(p) > self.encoder_points:
            p = p[np.sort(rng.choice(len(p), self.encoder_points, replace=False))]
        return np.asarray(prior.encode(p, target))

    def score(self, prior, latent, points_world: np.ndarray, target: TargetFrame, rng) -> float:
        """Trimmed mean log-likelihood of up to `points` of the points, in nats above the level
        of the prior's own completion that holds `prior.mass` of its mass."""
        p = np.asarray(points_world, np.float64)
        if len(p) > self.points:
            p = p[np.sort(rng.choice(len(p), self.points, replace=False))]
        level = prior.calibration(latent)[0].level
        return trimmed_mean(model_log_likelihood(prior, latent, p, target) - level, self.trim)

    def decide(self, score: float, points: int) -> GateDecision:
        """The weight and decision a score gets from the calibrated range."""
        if self.range is None:
            return GateDecision("uncalibrated", 1.0, score, None, points, None)
        w = self.range.weight(score)
        what = "used" if w >= 1.0 else "left out" if w <= 0.0 else "down-weighted"
        rng_ = (self.range.zero, self.range.full)
        return GateDecision(what, w, score, rng_, points, self.range.quantiles.get("0.5"))

    def __call__(self, prior, points_world, target, rng) -> GateDecision:
        """The decision for one prior run (weight 1 when off or uncalibrated): the target points
        (above the seabed) are encoded on their own, as the calibration's views are, and
        scored under that latent; the score is the mean over `draws` encoder subsamples (one
        subsample of a big cloud is a noisy latent: +-0.2 nats/point between draws)."""
        if not self.enabled:
            return GateDecision("off", 1.0, None, None, 0, None)
        if self.range is None or not hasattr(prior, "calibration"):
            return GateDecision("uncalibrated", 1.0, None, None, 0, None)
        p = self.target_points(points_world, target)
        view = self.flow(prior)
        scores = self._draw_scores(view, p, target, rng, stop=True)
        score, boxes = float(np.mean(scores)), None
        if self.shift_for(target) > 0 and self.range.weight(score) > 0:
            boxes = {"0": score} | self.shift_scores(view, p, target, rng)
            score = min(boxes.values())
        decision = self.decide(score, min(len(p), self.points))
        return replace(decision, draws=len(scores), box_scores=boxes)

    def shift_scores(self, prior, points_world, target: TargetFrame, rng) -> dict[str, float]:
        """The score of the same points with the box moved +-`shift` m along its own y (each
        frame encodes the points afresh, with the decision's draws and stop rule). A one-sided
        view does not show where the target's plane of symmetry lies; the prior (an aircraft's,
        mirror-symmetric about the box's y = 0) reads the seen flank nearer that plane as a
        narrower body: a hull's flank 0.3 m nearer scores as a fuselage (issue-17-boxgate-19.md).
        The minimum over the shifts is the score of the widest reading within the box's error."""
        out, shift = {}, self.shift_for(target)
        for d in (shift, -shift):
            t = lateral(target, d)
            out[f"{d:+g}"] = float(
                np.mean(self._draw_scores(prior, points_world, t, rng, stop=True))
            )
        return out

    def shift_for(self, target: TargetFrame) -> float:
        """The lateral shift for this box: `shift`, at most `shift_share` of its length (the
        prior reads the points in box lengths, so a shift's effect on the score scales as
        shift / L: 0.3 m is 0.015 L of a 20 m hull, 0.043 L of a 7 m aircraft)."""
        if self.shift_share is None:
            return self.shift
        return min(self.shift, self.shift_share * float(np.asarray(target.size)[0]))

    def mean_score(self, prior, points_world, target: TargetFrame, rng) -> float:
        """The score of the points, encoded on their own, averaged over `draws` encoder draws
        (one draw when the encoder takes them all)."""
        scores = self._draw_scores(self.flow(prior), points_world, target, rng, stop=False)
        return float(np.mean(scores))

    def _draw_scores(self, prior, points_world, target: TargetFrame, rng, *, stop: bool):
        """Each encoder draw's score, in order. With `stop` (the decision's path) and a
        `stop_margin`, the draws end early once their running mean lies that far beyond the
        calibrated range (`settled`): the weight is then 0 or 1 whatever the later draws say,
        unless they differ from the first by several times their spread."""
        p = np.asarray(points_world, np.float64)
        scores = []
        for _ in range(self.draws if len(p) > self.encoder_points else 1):
            latent = self.encode(prior, p, target, rng)
            scores.append(self.score(prior, latent, p, target, rng))
            if stop and len(scores) < self.draws and self.settled(float(np.mean(scores))):
                break
        return scores

    def settled(self, score: float) -> bool:
        """Whether a running mean is `stop_margin` nats or more beyond the calibrated range."""
        m, r = self.stop_margin, self.range
        return m > 0 and r is not None and (score >= r.full + m or score <= r.zero - m)
