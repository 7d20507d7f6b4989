"""Nose or tail: the heading's 180-degree ambiguity, resolved by the shape prior's exact
likelihood of the measured points.

A plane of symmetry (or a footprint's long axis) gives the heading modulo 180 degrees. The
prior was trained in a target frame whose x axis points to the nose, and its encoder is not
invariant to turning the frame round, so the measured points are explained better under the
right heading. For both headings (the box turned 180 degrees about its own z axis) the cloud is
encoded and scored by the prior's applicability gate (`hfrecon.prior.gate.PriorGate.score`:
the trimmed mean log-likelihood per point over the completion's own mass level). The better
heading wins when it is better by at least `margin` nats per point AND the gate lets the prior
in under it (the prior explains this target at all); otherwise the heading stays as found and
the nose/tail is reported as ambiguous. Confidence: 1 - exp(-gain / margin) when resolved,
0 when ambiguous.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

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


def turned(rpy_deg) -> tuple[float, float, float]:
    """roll, pitch, yaw (deg) of the frame turned 180 degrees about its own z axis."""
    R = rpy_matrix(rpy_deg) @ np.diag([-1.0, -1.0, 1.0])
    r = Rotation.from_matrix(R).as_euler("xyz", degrees=True)
    return (round(float(r[0]), 4), round(float(r[1]), 4), round(float(r[2]), 4))


def resolve(det: Detection, prior, gate, *, margin: float) -> NoseTail:
    """Score the detection's cluster under both headings (see the module docstring)."""
    pts = np.asarray(det.points, float)
    scores, weights = [], []
    for rpy in (det.rpy_deg, turned(det.rpy_deg)):
        target = TargetFrame.from_pose(det.center, rpy, det.size)
        rng = np.random.default_rng(ENCODER_SEED)  # the same draws under both headings
        d = gate.decide(gate.mean_score(prior, pts, target, rng), len(pts))
        scores.append(float(d.score))
        weights.append(float(d.weight))
    gain = abs(scores[1] - scores[0])
    best = int(scores[1] > scores[0])
    if weights[best] <= 0.0:
        reason = "the prior does not explain this target (gate: left out)"
    elif gain < margin:
        reason = f"both headings explain the points alike (gain {gain:.3f} < {margin} nats/point)"
    else:
        conf = float(1.0 - np.exp(-gain / margin))
        why = f"gain {gain:.3f} nats/point for the {'turned' if best else 'detected'} heading"
        return NoseTail("resolved", bool(best), (scores[0], scores[1]), (weights[0], weights[1]),
                        conf, why)  # fmt: skip
    return NoseTail("ambiguous", False, (scores[0], scores[1]), (weights[0], weights[1]), 0.0,
                    reason)  # fmt: skip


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
    from hfrecon.prior import ShapePrior
    from hfrecon.prior.gate import PriorGate

    prior = ShapePrior.from_config(cfg.prior)
    gate = PriorGate.from_config(cfg.prior, prior.card)  # the cluster is above the seabed
    nt = resolve(det, prior, gate, margin=cfg.detect.nose_tail_margin)
    return dataclasses.replace(apply(det, nt), nose_tail_note=_note(nt))


def _note(nt: NoseTail) -> str:
    s = ", ".join(f"{v:.3f}" for v in nt.scores)
    w = ", ".join(f"{v:.2f}" for v in nt.weights)
    return f"{nt.reason}; scores (detected, turned) {s} nats/point; gate weights {w}"
