"""The box's frame on a one-sided view, searched by the prior's applicability gate.

On a side pass the box's centre is the least certain part of the detection: across the
heading it follows the plane of symmetry found from free space (`unseen.py`), in height it
follows a top the sensor may never have looked above (`height.py`) and a bottom put at the
seabed plane (a buried target starts below it, a target on its gear above). The prior's model
frame is the box's centre and length, so a centre 0.7 m off costs the gate 0.3-0.6 nats/point
(side_pass: the true box 1.19, its centre moved down 0.75 m 0.85; docs/dev-notes/
issue-17-detect-2.md) and the fused F more. The gate's score measures how well the prior, in a
frame, explains the measured points: the plane offset and then the height are moved in steps
of `step` x the box length, and a move is kept only when it raises the score by `margin`
(the score's draws are shared between the candidates, so their noise is shared too).

Off by default (`detect.frame_step = 0`): measured on the suite with step 0.05 (docs/target.md),
the gate's score rose with moves that took the plane the wrong way as often as the right way
(side_pass: the plane 0.94 m off -> 0.46 m, fused F 0.656 -> 0.816; a320-port-near 0.17 m ->
0.75 m, F 0.823 -> 0.643; b737-port-far-yaw F 0.763 -> 0.582), and its height moves made the
centre's height worse on 2 of 3 dives: a higher score is not a better frame here.

`shifted` moves the box: across the heading the plane of symmetry moves by `dy` and the box's
width is refitted to hold the seen cluster and its mirror image about the new plane; up and down
the box slides by `dz` (below the seabed plane: buried) but always holds the cluster.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from hfrecon.geometry import rpy_matrix
from hfrecon.target_detect.fit import Detection

PLANE_STEPS = (-2, -1, 1, 2)  # plane offsets tried, in steps
HEIGHT_STEPS = (-1, 1)  # heights tried, in steps
CLUSTER_QUANTILES = (0.5, 99.5)  # the cluster's extent (as the box fit takes it)


def shifted(det: Detection, dy: float, dz: float, margin: float) -> Detection:
    """`det` with its plane of symmetry moved by `dy` (m, along the box's y) and the box slid by
    `dz` (m, along its z), refitted to hold its cluster (`margin` m on each side)."""
    R = rpy_matrix(det.rpy_deg)
    c = np.asarray(det.center, float)
    half = 0.5 * np.asarray(det.size, float)
    local = (np.asarray(det.points, float) - c) @ R
    q = np.percentile(local, CLUSTER_QUANTILES, axis=0) if len(local) else np.zeros((2, 3))
    half_y = float(max(abs(q[0, 1] - dy), abs(q[1, 1] - dy))) + margin
    lo_z = min(-half[2] + dz, float(q[0, 2]) - margin)
    hi_z = max(half[2] + dz, float(q[1, 2]) + margin)
    lo = np.array([-half[0], dy - half_y, lo_z])
    hi = np.array([half[0], dy + half_y, hi_z])
    center = c + R @ ((lo + hi) / 2)
    size = hi - lo
    r4 = lambda v: tuple(round(float(x), 4) for x in v)  # noqa: E731
    return dataclasses.replace(det, center=r4(center), size=r4(size))


@dataclasses.dataclass(frozen=True)
class FrameSearch:
    """What the search found: the moves kept (m) and the scores before and after."""

    dy: float
    dz: float
    score_before: float
    score_after: float
    tried: int

    def note(self) -> str:
        """One line for the detection's note."""
        if self.dy == 0.0 and self.dz == 0.0:
            return (
                f"frame kept (score {self.score_before:.3f}; {self.tried} moves tried, "
                "none better by the margin)"
            )
        return (
            f"frame moved by the gate score: plane {self.dy:+.2f} m, height {self.dz:+.2f} m "
            f"(score {self.score_before:.3f} -> {self.score_after:.3f})"
        )


def search(
    det: Detection, score, *, step: float, margin: float, fit_margin: float, start, height=True
):
    """(the detection in the frame found, FrameSearch). `score(det) -> float` is the gate's
    score of a box; `start` the score of `det` itself; steps of `step` x the box length;
    `fit_margin`: the box fit's margin per side (`detect.margin`); `height`: the height too."""
    unit = step * float(det.size[0])
    best, best_s, dy, dz, tried = det, float(start), 0.0, 0.0, 0
    for axis, steps in (("y", PLANE_STEPS), ("z", HEIGHT_STEPS if height else ())):
        if not steps:
            continue
        cands = []
        for k in steps:
            ddy, ddz = (dy + k * unit, dz) if axis == "y" else (dy, dz + k * unit)
            cand = shifted(det, ddy, ddz, fit_margin)
            cands.append((float(score(cand)), ddy, ddz, cand))
            tried += 1
        s, ddy, ddz, cand = max(cands, key=lambda t: t[0])
        if s >= best_s + margin:
            best, best_s, dy, dz = cand, s, ddy, ddz
    return best, FrameSearch(round(dy, 4), round(dz, 4), float(start), best_s, tried)
