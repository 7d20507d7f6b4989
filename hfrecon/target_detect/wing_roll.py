"""The roll of a one-sided view from the near wing's slope.

Mirror consistency cannot tell a side pass's roll (the unseen half is not measured), so a
one-sided box is fitted at roll 0. The near wing is seen whole: its top rises away from the
fuselage by the roll plus the dihedral (the side's sign on the roll: a port view sees the
port wing, which a positive roll lifts). Method: in the roll-0 box's frame, the cluster's
points on the sensors' side more than `INNER` m from the plane of symmetry, in `BIN` m bins
across the heading; per bin (`MIN_POINTS` or more) the `QUANTILE` percentile of the height;
the Theil-Sen slope of height against the distance from the plane. The roll is taken (as
side x slope) only when the slope is at least `detect.wing_roll_deg`: a dihedral and the
seen-from-one-side scatter read up to 6.3 deg on the suite's unrolled aircraft.

Measured on the suite's 12 one-sided aircraft views (work/det/diag_wing8.py, the box on the
axis nearest the true one; docs/dev-notes/issue-17-detect-8.md): f16-port-roll-buried +11.2
(true +12), citation-port-roll -5.5 (true -10), the unrolled ten -2.9 .. +6.3 (b737 +6.3,
a320-port +5.4).

The wing reads the roll PLUS its dihedral; the fin has none: a plate in the plane of symmetry,
standing above the fuselage, it leans by the roll itself (`fin_lean`, `detect.wing_roll_fin`:
where the wing rolls the box, the roll is the fin's lean when a fin is found, of the wing's
sign and within `FIN_AGREE_DEG` of the wing's roll). Its seen face
leans a little toward the plane as the fin thins to its tip (toward the sensor's side: the
suite's unrolled views read -2.9 .. +6.2 deg, one twin-finned f18 -2.9), so it gives the roll's
size where the wing says there is one, not whether there is one: citation-port-roll -8.5 (true
-10, the wing -5.5), f16-port-roll-buried +11.3 (true +12, the wing +11.2).
"""

from __future__ import annotations

import math

import numpy as np

INNER = 1.5  # m from the plane: the fuselage's half width left out
BIN = 0.5  # m
MIN_POINTS = 10
QUANTILE = 75.0
MIN_BINS = 3


def near_wing_slope(local, half_span: float, near: float) -> float | None:
    """The slope (deg) of the near wing's top rising away from the plane of symmetry; `local`
    (M, 3): the cluster in the box's frame (plane at y = 0, z up); `near` +1 when the sensors
    are on the +y side, -1 else. None with fewer than `MIN_BINS` bins."""
    u = near * np.asarray(local, float)[:, 1]
    h = np.asarray(local, float)[:, 2]
    ys, hs = [], []
    for a in np.arange(INNER, half_span, BIN):
        m = (u >= a) & (u < a + BIN)
        if m.sum() >= MIN_POINTS:
            ys.append(a + 0.5 * BIN)
            hs.append(float(np.percentile(h[m], QUANTILE)))
    if len(ys) < MIN_BINS:
        return None
    from hfrecon.target_detect.theil_sen import theil_sen

    return math.degrees(math.atan(theil_sen(ys, hs)[0]))


FIN_BIN = 0.15  # m of height per bin of the fin's points (`fin_lean`)
FIN_BIN_MIN = 5  # points a bin needs
FIN_MIN_BINS = 4  # bins the lean needs
FIN_AGREE_DEG = 5.0  # the fin's lean replaces the wing's roll only this near it, same sign


def fin_lean(local) -> float | None:
    """The roll (deg) the fin's lean says: the fin's points (`fin.fin_points`; `local` (M, 3)
    as `near_wing_slope`'s) in `FIN_BIN` height bins, each bin's median y, the Theil-Sen slope
    of y against the height; a roll r about x moves a point h above the axis by -h sin r
    across, so the roll is -atan(slope). None without a fin or with under `FIN_MIN_BINS` bins."""
    from hfrecon.target_detect.fin import fin_points

    local = np.asarray(local, float)
    m = fin_points(local)
    if m is None:
        return None
    fin = local[m]
    zs, ys = [], []
    for a in np.arange(float(fin[:, 2].min()), float(fin[:, 2].max()), FIN_BIN):
        b = (fin[:, 2] >= a) & (fin[:, 2] < a + FIN_BIN)
        if b.sum() >= FIN_BIN_MIN:
            zs.append(a + 0.5 * FIN_BIN)
            ys.append(float(np.median(fin[b, 1])))
    if len(zs) < FIN_MIN_BINS:
        return None
    from hfrecon.target_detect.theil_sen import theil_sen

    return -math.degrees(math.atan(theil_sen(zs, ys)[0]))


def wing_roll(
    det,
    origins,
    min_deg: float,
    droop_deg: float = 0.0,
    dihedral_deg: float = 0.0,
    fin: bool = False,
) -> float | None:
    """The roll (rad) of the one-sided detection `det` (fitted at roll 0) from its near wing's
    slope, or None when the slope is under `min_deg` in size (or not measured); with
    `droop_deg` > 0, also taken when the wing falls away from the fuselage by at least
    `droop_deg` (a slope of -`droop_deg` or less: a dihedral only ever lifts the tip), then
    as the slope less `dihedral_deg` (the wing's dihedral assumed: the roll lowered it by that
    much more than it reads). `fin`: a roll taken is the fin's lean instead where there is a
    fin (`fin_lean`) whose lean has the wing's sign and lies within `FIN_AGREE_DEG` of the
    wing's roll (a dihedral's worth: barge-port-yaw's deckhouse "leans" +14.3 where its deck
    reads -6.3); else the wing's."""
    from hfrecon.geometry import rpy_matrix

    R = rpy_matrix(det.rpy_deg)
    c = np.asarray(det.center, float)
    local = (np.asarray(det.points, float) - c) @ R
    if len(local) < MIN_POINTS:
        return None
    near = 1.0 if float(np.median((np.asarray(origins, float) - c) @ R[:, 1])) > 0 else -1.0
    slope = near_wing_slope(local, 0.5 * float(det.size[1]), near)
    if slope is None or (abs(slope) < min_deg and not (0.0 < droop_deg <= -slope)):
        return None
    if abs(slope) < min_deg:  # taken for the droop
        slope -= dihedral_deg
    roll = near * slope
    if fin and (lean := fin_lean(local)) is not None:
        if lean * roll > 0 and abs(lean - roll) <= FIN_AGREE_DEG:
            return math.radians(lean)
    return math.radians(roll)
