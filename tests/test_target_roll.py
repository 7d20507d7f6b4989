"""A one-sided view's roll from the near wing's slope, and the plane between two ridges."""

from __future__ import annotations

import math

import numpy as np

from hfrecon.target_detect.twin import between_ridges, symmetric_top
from hfrecon.target_detect.wing_roll import near_wing_slope


def _wing(rng, roll_deg: float, near: float, dihedral_deg: float = 0.0, n=20_000):
    """A fuselage (|y| < 1, top 1.2 m) and the near wing (y from 1 to 6 m on the `near` side,
    top at 0.3 m at the root) rising by roll + dihedral, in the box's frame."""
    y = rng.uniform(1.0, 6.0, n)
    slope = math.tan(math.radians(near * roll_deg + dihedral_deg))
    wing = np.column_stack([rng.uniform(-1, 1, n), near * y, 0.3 + slope * (y - 1.0)])
    body = np.column_stack(
        [rng.uniform(-5, 5, n), rng.uniform(-1, 1, n), rng.uniform(-0.5, 1.2, n)]
    )
    return np.concatenate([wing, body]) + rng.normal(0, 0.02, (2 * n, 3))


def test_the_near_wing_slope_reads_the_roll_with_the_side_sign():
    rng = np.random.default_rng(1)
    for near in (1.0, -1.0):
        for roll in (-12.0, 0.0, 10.0):
            got = near_wing_slope(_wing(rng, roll, near), 6.0, near)
            assert got is not None and abs(got - near * roll) < 1.0, (near, roll, got)


def test_no_wing_on_the_near_side_no_slope():
    rng = np.random.default_rng(2)
    body = np.column_stack(
        [rng.uniform(-5, 5, 5000), rng.uniform(-1, 1, 5000), rng.uniform(0, 1.2, 5000)]
    )
    assert near_wing_slope(body, 6.0, 1.0) is None


def _tops(rng, ys, n=3000):
    """Strips along x whose highest points lie at the given y's (booms or a fuselage), over a
    flat low wing from y -6 to +6."""
    parts = [np.column_stack([rng.uniform(-5, 5, 4 * n), rng.uniform(-6, 6, 4 * n),
                              rng.uniform(0.0, 0.3, 4 * n)])]  # fmt: skip
    for y in ys:
        parts.append(np.column_stack([rng.uniform(-5, 5, n), rng.normal(y, 0.1, n),
                                      rng.uniform(1.0, 1.5, n)]))  # fmt: skip
    return np.concatenate(parts)


def test_two_booms_put_the_plane_between_them():
    rng = np.random.default_rng(3)
    local = _tops(rng, [-1.5, 0.0, 1.5])  # booms about a pod at y = 0
    shifted = local + np.array([0.0, 0.4, 0.0])  # the plane at +0.4
    # the ridge on the far boom (-1.1): moved to the plane
    got = between_ridges(shifted, -5.6, -1.1, 95.0)
    assert abs(got - 0.4) < 0.2
    y = symmetric_top(shifted, -5.6, 95.0)
    assert y is not None and abs(y - 0.4) < 0.2


def test_one_ridge_is_kept():
    rng = np.random.default_rng(4)
    local = _tops(rng, [0.0])
    assert between_ridges(local, -6.0, 0.05, 95.0) == 0.05


def test_wing_roll_taken_only_above_the_threshold():
    import dataclasses

    from pipeline_fakes import fake_detection

    from hfrecon.target_detect.wing_roll import wing_roll

    rng = np.random.default_rng(5)
    base = fake_detection(0.0)  # centre (0, 0, 1), 10 x 8 x 3 m, yaw 0
    c = np.asarray(base.center)
    origins = np.tile([0.0, 12.0, 5.0], (10, 1))  # the sensors on the +y (port) side
    rolled = dataclasses.replace(base, points=_wing(rng, 12.0, 1.0, n=8000) + c)
    got = wing_roll(rolled, origins, 8.0)
    assert got is not None and abs(math.degrees(got) - 12.0) < 1.5
    level = dataclasses.replace(base, points=_wing(rng, 4.0, 1.0, n=8000) + c)
    assert wing_roll(level, origins, 8.0) is None  # a dihedral's slope: roll 0 kept
    starboard = np.tile([0.0, -12.0, 5.0], (10, 1))  # the near wing is the -y one
    low = dataclasses.replace(base, points=_wing(rng, 12.0, -1.0, n=8000) + c)
    got = wing_roll(low, starboard, 8.0)
    assert got is not None and abs(math.degrees(got) - 12.0) < 1.5


def test_a_drooping_wing_rolls_the_box_only_with_the_droop_on():
    import dataclasses

    from pipeline_fakes import fake_detection

    from hfrecon.target_detect.wing_roll import wing_roll

    rng = np.random.default_rng(6)
    base = fake_detection(0.0)
    c = np.asarray(base.center)
    port = np.tile([0.0, 12.0, 5.0], (10, 1))
    starboard = np.tile([0.0, -12.0, 5.0], (10, 1))
    # port view, rolled -7 deg: the near (port) wing falls away from the fuselage
    down = dataclasses.replace(base, points=_wing(rng, -7.0, 1.0, n=8000) + c)
    assert wing_roll(down, port, 8.0) is None  # under the threshold in size: roll 0
    got = wing_roll(down, port, 8.0, droop_deg=5.0)
    assert got is not None and abs(math.degrees(got) + 7.0) < 1.5
    assert wing_roll(down, port, 8.0, droop_deg=8.0) is None  # falls by less than 8
    # starboard view, rolled +7 deg: the near (starboard) wing falls: roll +7
    low = dataclasses.replace(base, points=_wing(rng, 7.0, -1.0, n=8000) + c)
    got = wing_roll(low, starboard, 8.0, droop_deg=5.0)
    assert got is not None and abs(math.degrees(got) - 7.0) < 1.5
    # a 7 deg dihedral (tip up) at roll 0 is never taken for a droop
    level = dataclasses.replace(base, points=_wing(rng, 0.0, 1.0, 7.0, n=8000) + c)
    assert wing_roll(level, port, 8.0, droop_deg=5.0) is None
    # droop only (wing_roll_deg 0 in the config: min_deg inf): a rising 12 deg is not taken
    up = dataclasses.replace(base, points=_wing(rng, 12.0, 1.0, n=8000) + c)
    assert wing_roll(up, port, math.inf, droop_deg=5.0) is None
    got = wing_roll(down, port, math.inf, droop_deg=5.0)
    assert got is not None and abs(math.degrees(got) + 7.0) < 1.5
    # the dihedral assumed where the droop is taken: the roll lowered the wing by that much more
    got = wing_roll(down, port, 8.0, droop_deg=5.0, dihedral_deg=2.5)
    assert got is not None and abs(math.degrees(got) + 9.5) < 1.5
    got = wing_roll(low, starboard, 8.0, droop_deg=5.0, dihedral_deg=2.5)
    assert got is not None and abs(math.degrees(got) - 9.5) < 1.5
    rolled = dataclasses.replace(base, points=_wing(rng, 12.0, 1.0, n=8000) + c)
    got = wing_roll(rolled, port, 8.0, droop_deg=5.0, dihedral_deg=2.5)  # not a droop: as read
    assert got is not None and abs(math.degrees(got) - 12.0) < 1.5


def _fin(rng, roll_deg: float, n: int = 3000) -> np.ndarray:
    """A fin over x in [-7.5, -5.5] standing from the body's top (1.2 m) to 2.6 m, in the
    plane of symmetry rolled by `roll_deg` about x (y = -z sin(roll)), thin (2 cm)."""
    z = rng.uniform(1.2, 2.6, n)
    y = -z * math.sin(math.radians(roll_deg)) + rng.normal(0, 0.02, n)
    return np.column_stack([rng.uniform(-7.5, -5.5, n), y, z])


def test_the_fin_leans_by_the_roll_and_gives_it_where_the_wing_rolls_the_box():
    import dataclasses

    from pipeline_fakes import fake_detection

    from hfrecon.target_detect.wing_roll import fin_lean, wing_roll

    rng = np.random.default_rng(7)
    for roll in (-10.0, 0.0, 12.0):
        pts = np.concatenate([_wing(rng, roll, 1.0, n=8000), _fin(rng, roll)])
        got = fin_lean(pts)
        assert got is not None and abs(got - roll) < 1.0, (roll, got)
    assert fin_lean(_wing(rng, 0.0, 1.0, n=8000)) is None  # no fin
    base = fake_detection(0.0)
    c = np.asarray(base.center)
    port = np.tile([0.0, 12.0, 5.0], (10, 1))
    # the wing reads roll + dihedral (-10 + 3: a droop of 7), the fin the roll (-10)
    pts = np.concatenate([_wing(rng, -10.0, 1.0, 3.0, n=8000), _fin(rng, -10.0)])
    down = dataclasses.replace(base, points=pts + c)
    got = wing_roll(down, port, 8.0, droop_deg=5.0)
    assert got is not None and abs(math.degrees(got) + 7.0) < 1.5
    got = wing_roll(down, port, 8.0, droop_deg=5.0, fin=True)
    assert got is not None and abs(math.degrees(got) + 10.0) < 1.0
    # the fin gives the roll's size only where the wing rolls the box
    pts = np.concatenate([_wing(rng, 0.0, 1.0, n=8000), _fin(rng, -6.0)])
    level = dataclasses.replace(base, points=pts + c)
    assert wing_roll(level, port, 8.0, droop_deg=5.0, fin=True) is None
    # a "fin" leaning the other way, or far from the wing's roll, is not taken (a deckhouse)
    for lean in (6.0, -16.0):
        pts = np.concatenate([_wing(rng, -7.0, 1.0, n=8000), _fin(rng, lean)])
        other = dataclasses.replace(base, points=pts + c)
        got = wing_roll(other, port, 8.0, droop_deg=5.0, fin=True)
        assert got is not None and abs(math.degrees(got) + 7.0) < 1.5, (lean, got)


def test_wing_roll_fin_reaches_the_detector():
    from hfrecon.config import DetectConfig, load_config
    from hfrecon.target_detect.detector import Detector

    cfg = load_config(overrides=["detect.wing_roll_fin=false"])
    assert Detector.from_config(cfg.detect).wing_roll_fin is False
    assert Detector.from_config(DetectConfig()).wing_roll_fin is True
