"""Nose or tail: the heading's 180-degree ambiguity, told by two independent evidences.

A plane of symmetry (or a footprint's long axis) gives the heading modulo 180 degrees. Two
evidences tell the nose from the tail:

- the prior's exact likelihood: the prior was trained in a target frame whose x axis points to
  the nose, and its encoder is not invariant to turning the frame round; for both headings (the
  box turned 180 degrees about its own z axis) the cloud is encoded and scored by the prior's
  applicability gate (`hfrecon.prior.gate.PriorGate.score`); the gain is the better heading's
  score over the other's, in nats/point;
- the footprint's taper (`hfrecon.target_detect.taper.fin_cue`): the tail end (the fin)
  stands higher than the nose end; clear when its size is at least `cue_margin`.

The nose/tail is "resolved" only when both are clear (gain >= `margin`, cue >= `cue_margin`)
and AGREE, the gate lets the prior in under that heading and, with several heading axes, the
axis taken is also the one whose taper is clearly the largest; otherwise it is "ambiguous".
Measured on the suite (docs/target.md): on one-sided views the likelihood alone called the
wrong nose "resolved" on 4 of the 9 dives it resolved (gains 0.32-1.03 nats/point against
0.21-0.86 for the right ones); no margin separates them.

The heading `process` runs with when ambiguous: the one under which the gate gives the prior
the higher weight (the prior in under one heading and out under the other is a large F
difference; the nose under a prior used either way a small one: side_pass's true box turned
180 degrees, F 0.9606 vs 0.9597); when the weights are equal, the taper's heading if the
taper is clear, else the prior's better one. When the prior applies under neither heading,
the heading stays as found. Confidence: 1 - exp(-gain / margin) when resolved, 0 otherwise.

A one-sided view has more than one heading AXIS (`Detection.axes_deg`: the footprint's arms,
e.g. fuselage and wing, `hfrecon.target_detect.heading`): the box is fitted on each, and each
is scored under both headings; another axis than the footprint's first is taken when its
better heading beats the first axis's better heading by `margin` (the prior tells an aircraft
from an aircraft turned by 90 degrees more surely than nose from tail); when no axis is better
or worse than the first by the margin (the prior cannot choose), the axis whose taper is clear
and larger than every other's by `cue_margin` is taken (a wing seen from one side tapers less
than a fuselage with its fin). With `detect.axis_mirror` > 0, an axis whose box's cluster maps
onto itself better across a plane along it (`mirror_plane.axis_support`) by that margin than
the axis so chosen's is taken instead, when the gate lets the prior in under it (c337: the
prior took the wing by 1.23 to 0.90 nats/point; the mirror's supports 0.73 wing, 0.96
fuselage).

Then, on a one-sided view, the plane's offset may be chosen by the prior's likelihood
(`hfrecon.target_detect.plane_lik`, `detect.plane_prior`, off by default) and the box's
frame (plane offset, height) searched by the same gate score under the heading taken
(`hfrecon.target_detect.frame`, `detect.frame_step`, off by default).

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
    """What the two evidences found."""

    verdict: str  # "resolved" or "ambiguous"
    flipped: bool  # the nose is where the detection's -x pointed
    scores: tuple[float, float]  # (as detected, turned 180 deg), nats/point
    weights: tuple[float, float]  # the gate's weight of the prior under each
    confidence: float
    reason: str
    axis: int = 0  # which of the candidate boxes (heading axes) won
    axis_scores: tuple[float, ...] = ()  # each axis's better score
    cue: float = 0.0  # the taper cue of the axis taken (> 0: nose at the detection's +x)
    axis_cues: tuple[float, ...] = ()  # each axis's taper cue
    axis_supports: tuple[float, ...] = ()  # each axis's mirror support (when asked)


def frame_points(det: Detection, box_margin: float | None) -> np.ndarray:
    """The measured points the run's gate would score in the detection's box (its cluster when
    the scene is not kept or no margin is given)."""
    if det.scene is None or box_margin is None:
        return np.asarray(det.points, float)
    pts = det.scene[0]
    return pts[TargetFrame.from_pose(det.center, det.rpy_deg, det.size).inside(pts, box_margin)]


def _score(det: Detection, rpy, prior, gate, box_margin) -> tuple[float, float]:
    """(gate score, gate weight) of the detection's box under the heading `rpy`."""
    pts = gate.target_points(frame_points(det, box_margin))
    target = TargetFrame.from_pose(det.center, rpy, det.size)
    rng = np.random.default_rng(ENCODER_SEED)  # the same draws under every frame
    d = gate.decide(gate.mean_score(prior, pts, target, rng), len(pts))
    return float(d.score), float(d.weight)


def _scores(det: Detection, prior, gate, box_margin) -> tuple[list[float], list[float]]:
    both = [_score(det, rpy, prior, gate, box_margin) for rpy in (det.rpy_deg, turned(det.rpy_deg))]
    return [s for s, _ in both], [w for _, w in both]


def turned(rpy_deg) -> tuple[float, float, float]:
    """roll, pitch, yaw (deg) of the frame turned 180 degrees about its own z axis."""
    R = rpy_matrix(rpy_deg) @ np.diag([-1.0, -1.0, 1.0])
    r = Rotation.from_matrix(R).as_euler("xyz", degrees=True)
    return (round(float(r[0]), 4), round(float(r[1]), 4), round(float(r[2]), 4))


def _axis(
    best_of, weights_of, cues, margin: float, cue_margin: float, supports=(), mirror=0.0
) -> tuple[int, str]:
    """Which candidate axis (see the module docstring) and why; `supports` (each axis's best
    mirror support, `mirror_plane.axis_support`) with `mirror` > 0: another axis whose support
    is higher by `mirror` than the one chosen is taken (the gate letting the prior in)."""
    axis, why = _axis_prior(best_of, weights_of, cues, margin, cue_margin)
    if mirror > 0 and len(supports) == len(best_of):
        k = int(np.argmax(supports))
        if k != axis and supports[k] - supports[axis] >= mirror and max(weights_of[k]) > 0.0:
            return k, "the mirror's"
    return axis, why


def _axis_prior(best_of, weights_of, cues, margin: float, cue_margin: float) -> tuple[int, str]:
    axis = int(np.argmax(best_of))
    if axis and best_of[axis] - best_of[0] >= margin and max(weights_of[axis]) > 0.0:
        return axis, "the prior's"
    tie = all(abs(b - best_of[0]) < margin for b in best_of)
    k = _taper_axis(cues, cue_margin)
    if k and tie and max(weights_of[k]) > 0.0:
        return k, "the taper's (the prior cannot choose)"
    return 0, "the footprint's"


def _taper_axis(cues, cue_margin: float) -> int | None:
    """The axis whose taper is clear and larger than every other's by `cue_margin` (None: no
    such axis; a wing seen from one side tapers less than a fuselage with its fin)."""
    mag = [abs(c) for c in cues]
    k = int(np.argmax(mag))
    if mag[k] >= cue_margin and all(mag[k] - m >= cue_margin for i, m in enumerate(mag) if i != k):
        return k
    return None


def resolve(
    det: Detection,
    prior,
    gate,
    *,
    margin: float,
    others=(),
    box_margin: float | None = None,
    cue_margin: float = 0.05,
    mirror: float = 0.0,
) -> NoseTail:
    """Score the detection (and the `others`: the same target fitted on other heading axes)
    under both headings, read each one's taper (see the module docstring); `axis` says which
    box won; `mirror` > 0: the axis by the mirror's support too (`_axis`)."""
    from hfrecon.target_detect.mirror_plane import axis_support
    from hfrecon.target_detect.taper import detection_cue

    cands = [det, *others]
    per = [_scores(c, prior, gate, box_margin) for c in cands]
    cues = [detection_cue(c) for c in cands]
    best_of = [max(sc) for sc, _ in per]
    sup = tuple(axis_support(c) for c in cands) if mirror > 0 and len(cands) > 1 else ()
    axis, why_axis = _axis(best_of, [w for _, w in per], cues, margin, cue_margin, sup, mirror)
    scores, weights = per[axis]
    cue = cues[axis]
    gain = abs(scores[1] - scores[0])
    best = int(scores[1] > scores[0])
    extra: dict[str, Any] = {"axis": axis, "axis_scores": tuple(best_of), "cue": cue,
                             "axis_cues": tuple(cues), "axis_supports": sup}  # fmt: skip
    sc, wt = (scores[0], scores[1]), (weights[0], weights[1])
    axis_note = f"{why_axis} axis" if len(cands) > 1 else ""
    if weights[best] <= 0.0:
        reason = "the prior does not explain this target (gate: left out)"
        return NoseTail("ambiguous", False, sc, wt, 0.0, reason, **extra)
    cue_nose = int(cue < 0.0)  # the taper's heading: 0 as detected, 1 turned
    cue_clear = abs(cue) >= cue_margin
    name = ("detected", "turned")
    # with several heading axes the taper must single out the axis taken too (f18-stbd-far-high:
    # both evidences agreed on the nose of the wing axis, tapers 0.124 / 0.115)
    axis_sure = len(cands) == 1 or _taper_axis(cues, cue_margin) == axis
    if gain >= margin and cue_clear and cue_nose == best and axis_sure:
        conf = float(1.0 - np.exp(-gain / margin))
        why = (f"likelihood gain {gain:.3f} nats/point and taper {cue:+.3f} agree on the "
               f"{name[best]} heading")  # fmt: skip
        return NoseTail("resolved", bool(best), sc, wt, conf, _join(why, axis_note), **extra)
    if weights[0] == weights[1] and cue_clear:
        keep, how = cue_nose, "the taper's (the gate's weight is the same under both)"
    else:
        keep, how = best, "the one the prior explains better"
    if gain >= margin and cue_clear and cue_nose == best:
        what = f"likelihood (gain {gain:.3f}) and taper ({cue:+.3f}) agree, but not on the axis"
    elif gain >= margin and cue_clear:
        what = f"likelihood (gain {gain:.3f}) and taper ({cue:+.3f}) disagree"
    elif gain >= margin:
        what = f"likelihood gain {gain:.3f} but the taper is unclear ({cue:+.3f} < {cue_margin})"
    else:
        what = f"likelihood gain {gain:.3f} < {margin} nats/point (taper {cue:+.3f})"
    reason = f"{what}; kept the {name[keep]} heading, {how}"
    return NoseTail("ambiguous", bool(keep), sc, wt, 0.0, _join(reason, axis_note), **extra)


def _join(reason: str, axis_note: str) -> str:
    return f"{reason}; {axis_note} taken" if axis_note else reason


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
    `cfg.detect`: `nose_tail_margin`, `nose_tail_cue`) and, on a one-sided view, its frame
    searched by the gate's score (`detect.frame_step`, `frame_margin`)."""
    import math

    from hfrecon.prior import ShapePrior
    from hfrecon.prior.gate import PriorGate
    from hfrecon.target_detect.detector import Detector

    prior = ShapePrior.from_config(cfg.prior)
    gate = PriorGate.from_config(cfg.prior, prior.card, cfg.detect)  # as the run's gate
    others = []
    fit = Detector.from_config(cfg.detect)
    several = len(det.axes_deg) > 1 and det.scene is not None
    cands = [det]
    if several:
        # the axes are compared as the footprint's arms found them: the ridge's line (when on)
        # turns the chosen one only (turned first, the prior's axis choice flipped on
        # c182-stbd-near, and another axis's "ridge" is a wing's)
        # and without the wing's droop: an axis along the wing reads the fuselage's ends as a
        # "wing" falling away (f18-stbd-far-high -5.3 deg, box-port -6.5): the chosen one only
        plain = dataclasses.replace(fit, ridge_yaw=False, wing_droop_deg=0.0)
        pts, org = det.scene  # pyright: ignore[reportGeneralTypeIssues]
        cands = [plain(pts, origins=org, heading=math.radians(a)) for a in det.axes_deg]
        others = cands[1:]
    dcfg = cfg.detect
    nt = resolve(
        cands[0], prior, gate, margin=dcfg.nose_tail_margin, others=others,
        box_margin=cfg.workspace.margin, cue_margin=dcfg.nose_tail_cue, mirror=dcfg.axis_mirror,
    )  # fmt: skip
    chosen = cands[nt.axis]
    if several and (fit.ridge_yaw or fit.wing_droop_deg > 0):
        pts, org = det.scene  # pyright: ignore[reportGeneralTypeIssues]
        chosen = fit(pts, origins=org, heading=math.radians(det.axes_deg[nt.axis]))
    out = apply(chosen, nt)
    note = _note(nt)
    k = int(nt.flipped)
    if det.axes_deg and dcfg.plane_prior != "off" and nt.weights[k] > 0.0:
        from hfrecon.target_detect import plane_lik

        fixed = gate.target_points(frame_points(out, cfg.workspace.margin))  # the same points
        by = plane_lik.scorer(dcfg.plane_prior, prior, gate, fixed, ENCODER_SEED)
        out, dy, sc = plane_lik.choose(
            out, by, step=plane_lik.STEP, fit_margin=dcfg.margin, fin=plane_lik.fin_offset(out)
        )
        note = f"{note}; {plane_lik.note(dy, sc, dcfg.plane_prior)}"
    if det.axes_deg and dcfg.frame_step > 0 and nt.weights[k] > 0.0:
        from hfrecon.target_detect.frame import search

        def score(d: Detection) -> float:
            return _score(d, d.rpy_deg, prior, gate, cfg.workspace.margin)[0]

        out, fs = search(
            out, score, step=dcfg.frame_step, margin=dcfg.frame_margin, fit_margin=dcfg.margin,
            start=nt.scores[k], height=dcfg.frame_height,
        )  # fmt: skip
        note = f"{note}; {fs.note()}"
    return dataclasses.replace(out, nose_tail_note=note)


def _note(nt: NoseTail) -> str:
    s = ", ".join(f"{v:.3f}" for v in nt.scores)
    w = ", ".join(f"{v:.2f}" for v in nt.weights)
    axes = ""
    if len(nt.axis_scores) > 1:
        a = ", ".join(f"{v:.3f}" for v in nt.axis_scores)
        c = ", ".join(f"{v:+.3f}" for v in nt.axis_cues)
        m = ", ".join(f"{v:.3f}" for v in nt.axis_supports)
        m = f", mirror supports {m}" if m else ""
        axes = f"; heading axes' best scores {a}, tapers {c}{m}, axis {nt.axis} taken"
    return (
        f"{nt.reason}; scores (detected, turned) {s} nats/point; gate weights {w}; "
        f"taper {nt.cue:+.3f}{axes}"
    )
