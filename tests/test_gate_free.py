"""hfrecon.prior.gate_free: the free space the prior's completion is checked against."""

import numpy as np

from hfrecon.geometry import TargetFrame, make_T
from hfrecon.prior.gate_free import FreeSpace, completion_world


def _space(stop: float = 0.0) -> FreeSpace:
    box = TargetFrame(make_T(np.eye(3), np.array([5.0, 0.0, 0.0])), np.array([4.0, 2.0, 2.0]))
    return FreeSpace.around(box, pad=1.0, resolution=0.1, stop=stop)


def test_around_covers_the_box_and_the_pad():
    fs = _space()
    assert np.allclose(fs.lower, [2.0, -2.0, -2.0])
    assert fs.passes.shape == (60, 40, 40) and fs.hits.shape == fs.passes.shape
    assert fs.passes.dtype == np.float32 and not fs.passes.any()


def test_a_ray_marks_its_cells_free_and_its_hit_not():
    fs = _space()
    fs.add(np.array([0.0, 0.05, 0.05]), np.array([[6.05, 0.05, 0.05]]))
    on_ray = np.array([[4.05, 0.05, 0.05], [3.05, 0.05, 0.05]])
    beside = np.array([[4.05, 0.55, 0.05]])  # no ray there
    at_hit, next_to_hit = np.array([[6.05, 0.05, 0.05]]), np.array([[5.95, 0.05, 0.05]])
    outside = np.array([[20.0, 0.0, 0.0]])
    assert fs.hits.sum() == 1
    assert fs.free_share(on_ray, min_passes=1, margin=1) == 1.0
    assert fs.free_share(beside, min_passes=1, margin=1) == 0.0
    assert fs.free_share(at_hit, min_passes=1, margin=0) == 0.0
    # one cell short of the hit: free without a margin, near the surface with one
    assert fs.free_share(next_to_hit, min_passes=1, margin=0) == 1.0
    assert fs.free_share(next_to_hit, min_passes=1, margin=1) == 0.0
    assert fs.free_share(outside, min_passes=1, margin=0) == 0.0
    # one ray is not enough where two are asked for; a second one is
    assert fs.free_share(on_ray, min_passes=2, margin=1) == 0.0
    fs.add(np.array([0.0, 0.05, 0.05]), np.array([[6.05, 0.05, 0.05]]))
    assert fs.free_share(on_ray, min_passes=2, margin=1) == 1.0
    mixed = np.concatenate([on_ray, beside, outside])
    assert fs.free_share(mixed, min_passes=1, margin=1) == 0.5


def test_the_stop_keeps_the_cells_before_the_hit_unpassed():
    fs = _space(stop=0.3)
    fs.add(np.array([0.0, 0.05, 0.05]), np.array([[6.05, 0.05, 0.05]]))
    assert fs.free_share(np.array([[5.85, 0.05, 0.05]]), min_passes=1, margin=0) == 0.0
    assert fs.free_share(np.array([[5.55, 0.05, 0.05]]), min_passes=1, margin=0) == 1.0


def test_near_mask_grows_with_the_margin():
    fs = _space()
    fs.hits[30, 20, 20] = 1
    assert fs.near_mask(0).sum() == 1
    assert fs.near_mask(1).sum() == 27
    assert fs.near_mask(2).sum() == 125


def test_completion_world_maps_the_calibration_samples():
    class Prior:
        def calibration(self, latent):
            return None, np.array([[0.0, 0.0, 0.0], [1.0, 2.0, 3.0]]) * latent

        def to_world(self, x, target):
            return x + target.T_world_target[:3, 3]

    box = TargetFrame(make_T(np.eye(3), np.array([1.0, 0.0, 0.0])), np.ones(3))
    out = completion_world(Prior(), 2.0, box)
    assert np.allclose(out, [[1.0, 0.0, 0.0], [3.0, 4.0, 6.0]])
