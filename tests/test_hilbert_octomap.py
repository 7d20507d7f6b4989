import numpy as np
import pytest

from hfrecon.errors import InputError
from hfrecon.geometry import make_T
from hfrecon.mapping.octomap_baseline import octomap_grid
from hfrecon.types import Frame, GridSpec

SPEC = GridSpec(origin=np.array([0.05, -0.45, -0.45]), resolution=0.1, shape=(60, 10, 10))


def test_single_ray_hit_occupied_path_free_rest_unknown():
    hit = np.array([[4.05, 0.05, 0.05]])
    g = octomap_grid([(np.zeros(3), hit)], SPEC, 0.1)
    assert g.shape == SPEC.shape and g.dtype == np.float32
    assert g[40, 5, 5] > 0.5  # the hit's cell
    assert np.all(g[5:39, 5, 5] < 0.5)  # cells the beam crossed
    assert g[50, 5, 5] == 0.5 and g[20, 0, 0] == 0.5  # beyond the hit, off the beam
    assert np.count_nonzero(g != 0.5) == 41


def test_frames_and_pairs_give_the_same_grid():
    rng = np.random.default_rng(0)
    pts = rng.uniform([3, -0.4, -0.4], [5, 0.4, 0.4], (50, 3))
    T = make_T(np.eye(3), np.array([0.2, 0.0, 0.0]))
    frame = Frame(stamp_ns=0, T_world_sensor=T, points=pts - T[:3, 3])
    a = octomap_grid([frame], SPEC, 0.1)
    b = octomap_grid([(T[:3, 3], pts)], SPEC, 0.1)
    np.testing.assert_array_equal(a, b)


def test_bad_points_are_input_errors():
    with pytest.raises(InputError):
        octomap_grid([(np.zeros(3), np.array([[np.nan, 0, 0]]))], SPEC, 0.1)
    with pytest.raises(InputError):
        octomap_grid([], SPEC, 0.0)
