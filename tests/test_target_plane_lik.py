"""The plane's offset chosen by a likelihood score among candidate planes (plane_lik)."""

from __future__ import annotations

import numpy as np

from hfrecon.config import load_config
from hfrecon.target_detect.fit import Detection
from hfrecon.target_detect.plane_lik import choose, fin_offset, offsets


def _det(points=None, scene=True) -> Detection:
    """A one-sided box at the origin, heading +x, its cluster on the +y side."""
    rng = np.random.default_rng(0)
    if points is None:
        points = np.column_stack(
            [rng.uniform(-4, 4, 500), rng.uniform(0.1, 1.0, 500), rng.uniform(0.0, 1.0, 500)]
        )
    origins = np.tile([0.0, 20.0, 1.0], (len(points), 1))
    return Detection(
        center=(0.0, 0.0, 0.5),
        rpy_deg=(0.0, 0.0, 0.0),
        size=(8.1, 2.1, 1.1),
        seabed_normal=(0.0, 0.0, 1.0),
        seabed_offset=0.0,
        symmetry_normal_world=(0.0, 1.0, 0.0),
        confidence={"symmetry": 0.0},
        counts={},
        points=points,
        scene=(points, origins) if scene else None,
        axes_deg=(0.0,),
    )


def test_offsets_are_symmetric_and_hold_the_fin():
    assert offsets(0.1) == [-0.3, -0.2, -0.1, 0.0, 0.1, 0.2, 0.3]
    assert offsets(0.1, fin=0.17) == [-0.3, -0.2, -0.1, 0.0, 0.1, 0.17, 0.2, 0.3]
    assert offsets(0.1, fin=0.2) == offsets(0.1)  # already there


def test_the_best_scoring_plane_is_taken_and_the_box_moves_there():
    det = _det()

    def score(d: Detection) -> float:  # peaked at a plane 0.2 m toward -y
        return -((d.center[1] + 0.2) ** 2)

    out, dy, scores = choose(det, score, step=0.1, fit_margin=0.05)
    assert dy == -0.2 and len(scores) == 7
    assert abs(out.center[1] + 0.2) < 1e-6
    # the width refitted: the cluster (y up to 1.0) and its mirror image about y = -0.2
    assert out.size[1] > det.size[1]


def test_a_flat_score_keeps_the_plane():
    det = _det()
    out, dy, _ = choose(det, lambda d: 1.0, step=0.1, fit_margin=0.05)
    assert dy == 0.0 and out is det


def test_the_fin_is_a_candidate():
    det = _det()
    out, dy, _ = choose(
        det, lambda d: -abs(d.center[1] - 0.17), step=0.1, fit_margin=0.05, fin=0.17
    )
    assert dy == 0.17 and abs(out.center[1] - 0.17) < 1e-6


def test_no_fin_in_a_plain_slab():
    assert fin_offset(_det()) is None
    assert fin_offset(_det(scene=False)) is None


def test_off_by_default():
    assert load_config([], []).detect.plane_likelihood == 0.0
