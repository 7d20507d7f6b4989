"""The plane's offset chosen by a likelihood score among candidate planes (plane_lik)."""

from __future__ import annotations

import numpy as np

from hfrecon.config import load_config
from hfrecon.target_detect.fit import Detection
from hfrecon.target_detect.plane_lik import choose, fin_offset, offsets, scorer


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
    assert load_config([], []).detect.plane_prior == "off"


class _Prior:
    """A stand-in prior whose completion is the slab |y| <= 0.45 of the frame whatever the points
    (the encoder ignores them): the measured points (y 0.1 .. 1.0 about the plane 0) lie on it
    when the frame's plane is at y = 0.55, beyond the offsets tried (0.3 at most)."""

    def to_world(self, x, tf):
        return tf.to_world(np.asarray(x, float))

    def calibration(self, latent):
        g = np.linspace(-0.45, 0.45, 19)
        x, y, z = np.meshgrid(np.linspace(-4, 4, 33), g, np.linspace(-0.5, 0.5, 11))
        return None, np.column_stack([x.ravel(), y.ravel(), z.ravel()])


class _Gate:
    draws, encoder_points = 3, 2048

    def encode(self, prior, pts, tf, rng):
        return np.zeros(4)


def test_the_chamfer_takes_the_frame_whose_completion_meets_the_points():
    det = _det()
    score = scorer("chamfer", _Prior(), _Gate(), det.points, 0)
    _, dy, scores = choose(det, score, step=0.1, fit_margin=0.05)
    assert dy == 0.3 and scores[0.3] > scores[0.2] > scores[0.0] > scores[-0.3]
