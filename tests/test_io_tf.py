"""Transform buffer: chains across frames, interpolation (lerp + slerp), status, bounded history."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

from hfrecon.errors import InputError
from hfrecon.geometry import invert, make_T
from hfrecon.io.tf import (
    StampedTransform,
    Status,
    TfCycleError,
    TransformBuffer,
    quat_matrix,
    slerp,
)

S = 1_000_000_000


def tf(stamp, parent, child, T) -> StampedTransform:
    return StampedTransform(
        stamp, parent, child, T[:3, 3], Rotation.from_matrix(T[:3, :3]).as_quat()
    )


def rand_T(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return make_T(Rotation.random(rng=rng).as_matrix(), rng.normal(size=3) * 3)


def chain_buffer():
    """map -> odom -> base_link (dynamic, samples at 0 and 1 s) -> sonar_link (static)."""
    b = TransformBuffer(max_gap_ns=2 * S)
    T_mo, T_ob0, T_ob1, T_bs = rand_T(1), rand_T(2), rand_T(3), rand_T(4)
    b.add(tf(0, "map", "odom", T_mo))
    b.add(tf(S, "map", "odom", T_mo))
    b.add(tf(0, "odom", "base_link", T_ob0))
    b.add(tf(S, "odom", "base_link", T_ob1))
    b.add(tf(0, "base_link", "sonar_link", T_bs), static=True)
    return b, T_mo, T_ob0, T_ob1, T_bs


def test_chain_at_a_sample_is_the_product():
    b, T_mo, T_ob0, _, T_bs = chain_buffer()
    assert b.status("map", "sonar_link", 0) is Status.READY
    np.testing.assert_allclose(b.lookup("map", "sonar_link", 0), T_mo @ T_ob0 @ T_bs, atol=1e-12)
    assert b.root("sonar_link") == "map"
    assert b.path_to_root("sonar_link") == ["sonar_link", "base_link", "odom", "map"]


def test_lookup_between_branches_and_non_root_targets():
    b, T_mo, T_ob0, _, T_bs = chain_buffer()
    b.add(tf(0, "base_link", "dvl_link", rand_T(9)), static=True)
    np.testing.assert_allclose(b.lookup("odom", "sonar_link", 0), T_ob0 @ T_bs, atol=1e-12)
    expected = invert(rand_T(9)) @ T_bs
    np.testing.assert_allclose(b.lookup("dvl_link", "sonar_link", 0), expected, atol=1e-12)
    np.testing.assert_allclose(
        b.lookup("sonar_link", "map", 0), invert(T_mo @ T_ob0 @ T_bs), atol=1e-12
    )


def test_interpolation_is_lerp_and_slerp():
    b, T_mo, T_ob0, T_ob1, T_bs = chain_buffer()
    u = 0.3
    T = b.lookup("odom", "base_link", int(u * S))
    np.testing.assert_allclose(T[:3, 3], (1 - u) * T_ob0[:3, 3] + u * T_ob1[:3, 3], atol=1e-12)
    rots = Rotation.from_matrix(np.stack([T_ob0[:3, :3], T_ob1[:3, :3]]))
    R_ref = Slerp([0.0, 1.0], rots)(u).as_matrix()
    np.testing.assert_allclose(T[:3, :3], R_ref, atol=1e-12)
    T_full = b.lookup("map", "sonar_link", int(u * S))
    np.testing.assert_allclose(T_full, T_mo @ T @ T_bs, atol=1e-12)


def test_slerp_takes_the_short_way_and_hits_the_ends():
    q0 = np.array([0.0, 0.0, 0.0, 1.0])
    q1 = -Rotation.from_euler("z", 90, degrees=True).as_quat()  # same rotation, far hemisphere
    mid = Rotation.from_quat(slerp(q0, q1, 0.5))
    assert mid.magnitude() == pytest.approx(np.pi / 4)
    np.testing.assert_allclose(
        quat_matrix(slerp(q0, q1, 1.0)), Rotation.from_quat(q1).as_matrix(), atol=1e-12
    )


def test_status_before_after_and_across_a_gap():
    b = TransformBuffer(max_gap_ns=S)
    for k in (0, 1, 5):  # a 4 s hole between 1 s and 5 s
        b.add(tf(k * S, "map", "base_link", rand_T(k)))
    assert b.status("map", "base_link", -1) is Status.NEVER  # before the history
    assert b.status("map", "base_link", S // 2) is Status.READY
    assert b.status("map", "base_link", 3 * S) is Status.NEVER  # gap longer than max_gap
    assert b.status("map", "base_link", 5 * S) is Status.READY  # exactly at a sample
    assert b.status("map", "base_link", 6 * S) is Status.WAIT  # newer poses may come
    assert b.status("map", "unknown", 0) is Status.WAIT


def test_out_of_order_and_repeated_samples():
    b = TransformBuffer()
    b.add(tf(2 * S, "map", "base_link", make_T(np.eye(3), [2, 0, 0])))
    b.add(tf(0, "map", "base_link", make_T(np.eye(3), [0, 0, 0])))
    b.add(tf(S, "map", "base_link", make_T(np.eye(3), [9, 9, 9])))
    b.add(tf(S, "map", "base_link", make_T(np.eye(3), [1, 0, 0])))  # re-sent: replaces
    assert b.num_samples() == 3
    np.testing.assert_allclose(b.lookup("map", "base_link", S // 2)[:3, 3], [0.5, 0, 0])
    np.testing.assert_allclose(b.lookup("map", "base_link", 3 * S // 2)[:3, 3], [1.5, 0, 0])


def test_quaternions_are_normalised_and_non_poses_are_refused():
    b = TransformBuffer()
    assert b.add(StampedTransform(0, "a", "b", (1.0, 2.0, 3.0), (0.0, 0.0, 0.0, 3.0)), static=True)
    assert b.add(StampedTransform(0, "b", "c", (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 2.0)), static=True)
    np.testing.assert_array_equal(b.lookup("a", "c", 123), make_T(np.eye(3), [1, 2, 3]))
    nan, inf = float("nan"), float("inf")
    for t, q in [
        ((nan, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0)),
        ((0.0, inf, 0.0), (0.0, 0.0, 0.0, 1.0)),
        ((0.0, 0.0, 0.0), (nan, 0.0, 0.0, 1.0)),
        ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0)),  # zero norm: no rotation at all
        ((0.0, 0.0, 0.0), (1e300, 1e300, 0.0, 0.0)),  # its norm overflows
    ]:
        assert not b.add(StampedTransform(5, "c", "d", t, q))
        assert not b.add(StampedTransform(5, "a", "b", t, q), static=True)
    assert b.parent("d") is None  # nothing of a refused sample is kept
    np.testing.assert_array_equal(b.lookup("a", "c", 123), make_T(np.eye(3), [1, 2, 3]))


@pytest.mark.parametrize(
    "edges, cycle",
    [
        ([("map", "odom"), ("odom", "base_link"), ("base_link", "map")],
         "map -> odom -> base_link -> map"),
        ([("map", "base_link"), ("base_link", "map")], "map -> base_link -> map"),
        ([("a", "a")], "a -> a"),
        # re-parenting base_link under its own child
        ([("map", "base_link"), ("base_link", "sonar"), ("sonar", "base_link")],
         "base_link -> sonar -> base_link"),
    ],
)  # fmt: skip
def test_an_edge_that_closes_a_cycle_is_named(edges, cycle):
    b = TransformBuffer()
    for parent, child in edges[:-1]:
        b.add(tf(0, parent, child, np.eye(4)))
    with pytest.raises(TfCycleError, match=f"^TF cycle: {cycle}$") as e:
        parent, child = edges[-1]
        b.add(tf(0, parent, child, np.eye(4)))
    assert e.value.cycle == cycle.split(" -> ")
    assert isinstance(e.value, InputError)


def test_world_frame_rules():
    b = TransformBuffer()
    b.add(tf(0, "base_link", "sonar", np.eye(4)), static=True)
    assert b.world_frame("sonar", moving=True) is None  # the vehicle: its /tf is not there yet
    assert b.world_frame("sonar", moving=False) == "base_link"
    assert b.world_frame("map", moving=True) is None  # unknown frame
    b.add(tf(0, "map", "base_link", np.eye(4)))
    assert b.world_frame("sonar", moving=True) == "map"
    assert b.world_frame("map", moving=True) == "map"  # a cloud in the world itself
    assert b.world_frame("base_link", moving=True) == "map"


def test_static_edges_answer_any_stamp_and_static_root():
    b, *_ = chain_buffer()
    assert b.status("base_link", "sonar_link", -10 * S) is Status.READY
    assert b.static_root("sonar_link") == "base_link"
    assert ("base_link", "sonar_link", True) in b.edges()


def test_prune_bounds_history_and_keeps_answers():
    b = TransformBuffer(max_gap_ns=S)
    dt = S // 100
    for k in range(10_000):
        b.add(StampedTransform(k * dt, "map", "base_link", (k * 0.01, 0.0, 0.0), (0, 0, 0, 1)))
    stamp = 9_990 * dt + dt // 2
    before = b.lookup("map", "base_link", stamp)
    b.prune(9_990 * dt + 1)
    assert b.num_samples() == 10  # the newest sample at the horizon and the 9 after it
    np.testing.assert_array_equal(b.lookup("map", "base_link", stamp), before)
    assert b.status("map", "base_link", 100 * dt) is Status.NEVER


def test_reparenting_starts_a_new_history():
    b = TransformBuffer()
    b.add(tf(0, "odom", "base_link", np.eye(4)))
    b.add(tf(S, "map", "base_link", np.eye(4)))
    assert b.parent("base_link") == "map" and b.num_samples() == 1


def test_returned_matrices_are_not_shared_with_the_buffer():
    b = TransformBuffer()
    b.add(tf(0, "base_link", "sonar_link", rand_T(5)), static=True)
    T = b.lookup("base_link", "sonar_link", 0)
    T[:] = 0.0
    np.testing.assert_allclose(b.lookup("base_link", "sonar_link", 0), rand_T(5), atol=1e-12)
