"""Nose or tail: the heading's 180-degree ambiguity, resolved by the shape prior's exact
likelihood of the measured points.

A plane of symmetry (or a footprint's long axis) gives the heading modulo 180 degrees. The
prior was trained in a target frame whose x axis points to the nose, and its encoder is not
invariant to turning the frame round, so the measured points are explained better under the
right heading. For both headings (the box turned 180 degrees about its own z axis) the cloud is
encoded and scored by the prior's applicability gate (`hfrecon.prior.gate.PriorGate.score`:
the trimmed mean log-likelihood per point over the completion's own mass level). The nose/tail
is "resolved" when the better heading is better by at least `margin` nats per point AND the
gate lets the prior in under it (the prior explains this target at all); otherwise it is
reported as ambiguous. The better heading is kept whenever the gate lets the prior in under it,
resolved or not: the run's gate judges the prior in that frame, and of two headings the points
cannot tell apart the one the prior explains better is no worse a guess (the other, turned
frame may leave the prior out). When the prior applies under neither, the heading stays as
found. Confidence: 1 - exp(-gain / margin) when resolved, 0 when ambiguous.

A one-sided view has more than one heading AXIS (`Detection.axes_deg`: the footprint's arms,
e.g. fuselage and wing, `hfrecon.target_detect.heading`): the box is fitted on each, and each
is scored under both headings; another axis than the footprint's first is taken only when its
better heading beats the first axis's better heading by `margin` (the prior tells an aircraft
from an aircraft turned by 90 degrees far more surely than nose from tail).

The points scored are the ones the run's gate scores: the measured points inside the box
(grown by the workspace margin) above the seabed.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from hfrecon.geometry import TargetFrame, rpy_matrix
from hfrecon.target_detect.fit import Detection

ENCODER_SEED = 0  # the same subsample of the cloud is encoded under both headings


@dataclass(frozen=True)
class NoseTail:
    """What the likelihood test found."""

    verdict: str  # "resolved" or "ambiguous"
    flipped: bool  # the nose is where the detection's -x pointed
    scores: tuple[float, float]  # (as detected, turned 180 deg), nats/point
    weights: tuple[float, float]  # the gate's weight of the prior under each
    confidence: float
    reason: str
    axis: int = 0  # which of the candidate boxes (heading axes) won
    axis_scores: tuple[float, ...] = ()  # each axis's better score


def frame_points(det: Detection, box_margin: float | None) -> np.ndarray:
    """The measured points the run's gate would score in the detection's box (its cluster when
    the scene is not kept or no margin is given)."""
    if det.scene is None or box_margin is None:
        return np.asarray(det.points, float)
    pts = det.scene[0]
    return pts[TargetFrame.from_pose(det.center, det.rpy_deg, det.size).inside(pts, box_margin)]


def _scores(det: Detection, prior, gate, box_margin) -> tuple[list[float], list[float]]:
    pts = gate.target_points(frame_points(det, box_margin))
    scores, weights = [], []
    for rpy in (det.rpy_deg, turned(det.rpy_deg)):
        target = TargetFrame.from_pose(det.center, rpy, det.size)
        rng = np.random.default_rng(ENCODER_SEED)  # the same draws under both headings
        d = gate.decide(gate.mean_score(prior, pts, target, rng), len(pts))
        scores.append(float(d.score))
        weights.append(float(d.weight))
    return scores, weights


def turned(rpy_deg) -> tuple[float, float, float]:
    """roll, pitch, yaw (deg) of the frame turned 180 degrees about its own z axis."""
    R = rpy_matrix(rpy_deg) @ np.diag([-1.0, -1.0, 1.0])
    r = Rotation.from_matrix(R).as_euler("xyz", degrees=True)
    return (round(float(r[0]), 4), round(float(r[1]), 4), round(float(r[2]), 4))


def resolve(
    det: Detection, prior, gate, *, margin: float, others=(), box_margin: float | None = None
) -> NoseTail:
    """Score the detection (and the `others`: the same target fitted on other heading axes)
    under both headings (see the module docstring); `axis` says which box won."""
    cands = [det, *others]
    per = [_scores(c, prior, gate, box_margin) for c in cands]
    best_of = [max(sc) for sc, _ in per]
    axis = int(np.argmax(best_of))
    if axis and (best_of[axis] - best_of[0] < margin or max(per[axis][1]) <= 0.0):
        axis = 0  # another axis only when the prior is clearly surer of it
    scores, weights = per[axis]
    gain = abs(scores[1] - scores[0])
    best = int(scores[1] > scores[0])
    extra: dict[str, Any] = {"axis": axis, "axis_scores": tuple(best_of)}
    if weights[best] <= 0.0:
        reason = "the prior does not explain this target (gate: left out)"
        return NoseTail("ambiguous", False, (scores[0], scores[1]), (weights[0], weights[1]),
                        0.0, reason, **extra)  # fmt: skip
    if gain < margin:
        reason = (
            f"both headings explain the points alike (gain {gain:.3f} < {margin} nats/point); "
            f"kept the {'turned' if best else 'detected'} one, the prior's better"
        )
        return NoseTail("ambiguous", bool(best), (scores[0], scores[1]), (weights[0], weights[1]),
                        0.0, reason, **extra)  # fmt: skip
    conf = float(1.0 - np.exp(-gain / margin))
    why = f"gain {gain:.3f} nats/point for the {'turned' if best else 'detected'} heading"
    return NoseTail("resolved", bool(best), (scores[0], scores[1]), (weights[0], weights[1]),
                    conf, why, **extra)  # fmt: skip


def apply(det: Detection, nt: NoseTail) -> Detection:
    """The detection with the heading the test chose and its nose/tail verdict."""
    conf = dict(det.confidence) | {"nose_tail": round(nt.confidence, 4)}
    rpy = turned(det.rpy_deg) if nt.flipped else det.rpy_deg
    normal = tuple(-v for v in det.symmetry_normal_world) if nt.flipped else None
    changes: dict = dict(rpy_deg=rpy, confidence=conf, nose_tail=nt.verdict)
    if normal is not None:
        changes["symmetry_normal_world"] = normal
    return dataclasses.replace(det, **changes)


def resolve_with_prior(det: Detection, cfg) -> Detection:
    """`det` with its nose/tail decided by the config's prior (`cfg.prior`: weights, gate;
    `cfg.detect.nose_tail_margin`)."""
    import math

    from hfrecon.prior import ShapePrior
    from hfrecon.prior.gate import PriorGate
    from hfrecon.target_detect.detector import Detector

    prior = ShapePrior.from_config(cfg.prior)
    gate = PriorGate.from_config(cfg.prior, prior.card, cfg.detect)  # as the run's gate
    others = []
    if len(det.axes_deg) > 1 and det.scene is not None:
        fit = Detector.from_config(cfg.detect)
        pts, org = det.scene
        others = [fit(pts, origins=org, heading=math.radians(a)) for a in det.axes_deg[1:]]
    nt = resolve(
        det, prior, gate, margin=cfg.detect.nose_tail_margin, others=others,
        box_margin=cfg.workspace.margin,
    )  # fmt: skip
    chosen = [det, *others][nt.axis]
    return dataclasses.replace(apply(chosen, nt), nose_tail_note=_note(nt))


def _note(nt: NoseTail) -> str:
    s = ", ".join(f"{v:.3f}" for v in nt.scores)
    w = ", ".join(f"{v:.2f}" for v in nt.weights)
    axes = ""
    if len(nt.axis_scores) > 1:
        a = ", ".join(f"{v:.3f}" for v in nt.axis_scores)
        axes = f"; heading axes' best scores {a}, axis {nt.axis} taken"
    return f"{nt.reason}; scores (detected, turned) {s} nats/point; gate weights {w}{axes}"
