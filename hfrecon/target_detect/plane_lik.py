"""A one-sided view's plane offset chosen by the prior (`detect.plane_prior`).

The nose/tail step scores the measured target points under the prior in each heading's frame
(`nose_tail`). The same kind of score is tried here on the plane of symmetry's offset: among
candidate planes (the box's own (the ridge's), the fin's (`fin.at_fin`) and offsets every
`STEP` m within `SPAN` of it), the box is moved across (`frame.shifted`: the width refitted to
hold the cluster and its mirror image) and the SAME points (the box's measured target points
above the seabed, taken once, so that no candidate gains or loses points) are encoded in each
candidate frame (the encoder's draws shared between the candidates) and scored:

- "likelihood": the gate's score (`PriorGate.mean_score`: the trimmed mean log-likelihood of
  the points above the completion's level);
- "chamfer": minus the mean distance (m) from each point to the nearest of the completion's
  samples (the calibration's decoded samples, `ShapePrior.calibration`, in the candidate frame),
  averaged over the gate's encoder draws.

The candidate with the highest score wins when it beats the box's own by `MARGIN`. It runs only
where the gate lets the prior in under the heading taken (aircraft); elsewhere the plane stays.

Off by default (`detect.plane_prior = "off"`): measured offline on the suite's side passes
(docs/dev-notes/issue-17-detect-10.md) the likelihood rises monotonically as the plane moves
toward the sensor (into the seen half), by 0.03-0.1 nats/point per 0.1 m, whatever the true
offset (a320-port-near, b737-port-far-yaw, t38-port-far-noisy, e90-stbd-near-high), so its
argmax is the edge of the range: the encoder adapts to each frame (a plane moved into the
fuselage is explained as a narrower fuselage), and feeding it the mirrored points too gives the
same trend (F a320-port-near 0.750 -> 0.652). The chamfer is not biased that way, but it is
shallow (its 512 samples lie farther apart than the 0.1 m steps) and its optimum is the range's
edge on 8 of the 13 boxes it scored: the suite's mean F with the detected target 0.846 -> 0.835,
within 0.02 of the true target's on 11 -> 7 of 20.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from hfrecon.geometry import rpy_matrix
from hfrecon.target_detect.fit import Detection
from hfrecon.target_detect.frame import shifted

STEP = 0.1  # m between the offsets tried
SPAN = 0.3  # m: offsets tried on either side of the box's plane
MARGIN = 0.0  # nats/point a candidate must beat the box's own score by


def offsets(step: float, fin: float | None = None) -> list[float]:
    """The candidate plane offsets (m, across the box from its plane): 0, every `step` within
    `SPAN`, and the fin's (`fin`, when given and not already there)."""
    n = int(np.floor(SPAN / step + 1e-9))
    out = [round(k * step, 4) for k in range(-n, n + 1)]
    if fin is not None and all(abs(fin - o) > 1e-3 for o in out):
        out.append(round(float(fin), 4))
    return sorted(out)


def fin_offset(det: Detection) -> float | None:
    """The fin's plane (m, across the box from its plane; `fin.at_fin` in the box's frame),
    None when there is no fin, or it is off the plane (a twin fin)."""
    from hfrecon.target_detect.fin import at_fin
    from hfrecon.target_detect.unseen import far_side, ridge_slope

    if det.scene is None or len(det.points) == 0:
        return None
    R = rpy_matrix(det.rpy_deg)
    c = np.asarray(det.center, float)
    local = (np.asarray(det.points, float) - c) @ R
    toward = far_side(local, (np.asarray(det.scene[1], float) - c) @ R)
    y = at_fin(local, 0.0, ridge_slope(local, toward))
    return None if y == 0.0 else float(y)


def choose(
    det: Detection,
    score: Callable[[Detection], float],
    *,
    step: float,
    fit_margin: float,
    fin: float | None = None,
) -> tuple[Detection, float, dict[float, float]]:
    """(the detection with the plane that scores best, its offset in m, {offset: score}).
    `score(det) -> float`: the likelihood score of a box; `fit_margin`: the box fit's margin
    per side (`detect.margin`)."""
    scores: dict[float, float] = {}
    boxes: dict[float, Detection] = {}
    for dy in offsets(step, fin):
        box = det if dy == 0.0 else shifted(det, dy, 0.0, fit_margin)
        boxes[dy] = box
        scores[dy] = float(score(box))
    best = max(scores, key=lambda k: (scores[k], -abs(k)))
    if best != 0.0 and scores[best] < scores[0.0] + MARGIN:
        best = 0.0
    return boxes[best], best, scores


def scorer(kind: str, prior, gate, points, seed: int) -> Callable[[Detection], float]:
    """The score of a box (higher: better) of the `kind` ("likelihood" or "chamfer", see the
    module docstring) for the fixed world `points`; `gate`: the run's `PriorGate`; `seed`: the
    encoder draws' seed, the same for every box."""
    from scipy.spatial import KDTree

    from hfrecon.geometry import TargetFrame

    pts = np.asarray(points, float)

    def likelihood(d: Detection) -> float:
        tf = TargetFrame.from_pose(d.center, d.rpy_deg, d.size)
        return float(gate.mean_score(prior, pts, tf, np.random.default_rng(seed)))

    def chamfer(d: Detection) -> float:
        tf = TargetFrame.from_pose(d.center, d.rpy_deg, d.size)
        rng = np.random.default_rng(seed)
        dist = []
        for _ in range(gate.draws if len(pts) > gate.encoder_points else 1):
            samples = prior.to_world(prior.calibration(gate.encode(prior, pts, tf, rng))[1], tf)
            dist.append(float(np.mean(KDTree(samples).query(pts)[0])))
        return -float(np.mean(dist))

    if kind == "likelihood":
        return likelihood
    if kind == "chamfer":
        return chamfer
    raise ValueError(f"unknown plane score {kind!r}")


def note(dy: float, scores: dict[float, float], kind: str) -> str:
    """One line for the detection's note."""
    if dy == 0.0:
        return f"plane kept by the {kind} (score {scores[0.0]:.3f}, {len(scores)} offsets)"
    return (
        f"plane moved by the {kind}: {dy:+.2f} m (score {scores[0.0]:.3f} -> "
        f"{scores[dy]:.3f}, {len(scores)} offsets)"
    )
