from typing import cast

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from synthetic_truth import (
    CENTRE,
    SIZE,
    GridMap,
    asymmetric_mesh,
    band_grid,
    box_mesh,
    grid_spec,
    target_mask,
    truth_arrays,
)  # fmt: skip

from hfrecon import evaluation as E
from hfrecon import mirror
from hfrecon.config import MeshConfig, load_config
from hfrecon.errors import ConfigError
from hfrecon.geometry import TargetFrame, transform_points
from hfrecon.meshing import Mesher
from hfrecon.mirror import OccupancyQuery
from hfrecon.types import GridSpec, Mesh

MESHER = Mesher.from_config(MeshConfig())  # the config's meshing, as a run has it

# Robustness margin (issue 9): a wrong plane or an asymmetric target may cost at most this much
# surface F-score against the Hilbert map alone.
MARGIN_F = 0.02


def test_reflection_flips_target_y_and_is_an_involution():
    target = TargetFrame.from_pose((10.0, -4.0, 2.0), (0.0, 0.0, 90.0), (12.0, 10.0, 4.0))
    M = mirror.reflection(target, (0.0, 1.0, 0.0), 0.0)
    p_t = np.array([[1.0, 2.0, 3.0], [-4.0, 0.0, 0.5]])
    got = target.to_target(transform_points(M, target.to_world(p_t)))
    np.testing.assert_allclose(got, [[1.0, -2.0, 3.0], [-4.0, 0.0, 0.5]], atol=1e-12)
    np.testing.assert_allclose(M @ M, np.eye(4), atol=1e-12)
    assert np.linalg.det(M[:3, :3]) == pytest.approx(-1.0)


def test_reflection_offset_and_unnormalised_normal():
    target = TargetFrame.from_pose((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (10.0, 10.0, 4.0))
    M = mirror.reflection(target, (0.0, 2.0, 0.0), 0.5)  # plane y = 0.5
    np.testing.assert_allclose(transform_points(M, np.array([[3.0, 0.0, 1.0]])), [[3.0, 1.0, 1.0]])
    M = mirror.reflection(target, (1.0, 1.0, 0.0), 0.0)  # plane x = -y swaps and negates x, y
    np.testing.assert_allclose(
        transform_points(M, np.array([[1.0, 0.0, 0.0]])), [[0.0, -1.0, 0.0]], atol=1e-12
    )


@pytest.mark.parametrize("normal", [(0.0, 0.0, 0.0), (np.nan, 1.0, 0.0)])
def test_bad_normal_is_a_config_error(normal):
    target = TargetFrame.from_pose((0, 0, 0), (0, 0, 0), (1, 1, 1))
    with pytest.raises(ConfigError, match="symmetry_normal"):
        mirror.reflection(target, normal, 0.0)


class _Logistic:
    """P(x) = sigmoid(y - 1): a map whose mirror image is known in closed form."""

    def query(self, points):
        return 1.0 / (1.0 + np.exp(-(points[:, 1] - 1.0)))


def test_mirror_grid_is_the_map_at_the_mirror_image(monkeypatch):
    spec = GridSpec(np.array([-1.0, -2.0, 0.0]), 0.5, (5, 9, 3))
    target = TargetFrame.from_pose((0.0, 0.5, 0.0), (0.0, 0.0, 0.0), (4.0, 4.0, 2.0))
    monkeypatch.setattr(mirror, "QUERY_CHUNK", 7)  # several chunks, ragged last one
    g = mirror.mirror_grid(_Logistic(), spec, target, (0.0, 1.0, 0.0), 0.0, seabed_clearance=None)
    y = spec.centres()[:, 1].reshape(spec.shape)
    expect = 1.0 / (1.0 + np.exp(-((1.0 - y) - 1.0)))  # mirror of y about y = 0.5 is 1 - y
    assert g.dtype == np.float32 and g.shape == spec.shape
    np.testing.assert_allclose(g, expect, rtol=1e-6)


def test_mirror_from_config_uses_the_target_pose():
    cfg = load_config(
        overrides=[
            "target.center=[0, 0.5, 0]",
            "target.size=[10, 10, 4]",
            "target.symmetry_offset=0.25",
            "mirror.seabed_clearance=0.4",
        ]
    )
    t = cfg.target
    target = TargetFrame.from_pose(t.center, t.rpy_deg, t.size)
    expert = mirror.Mirror.from_config(cfg.mirror)
    assert expert.seabed_clearance == 0.4
    spec = GridSpec(np.array([0.0, 0.0, 0.0]), 1.0, (1, 3, 1))
    expert = mirror.Mirror(seabed_clearance=None)  # _Logistic has no seabed
    g = expert(_Logistic(), spec, target, np.asarray(t.symmetry_normal), t.symmetry_offset)
    y = np.array([0.0, 1.0, 2.0])
    np.testing.assert_allclose(g.ravel(), 1 / (1 + np.exp(-((1.5 - y) - 1.0))), rtol=1e-6)


# --- robustness on the synthetic side pass (the -y half of the target is seen) -----------------


def _fuse(hilbert, mirrored):
    """Hilbert + mirror through the fusion registry's normalised product of experts."""
    try:
        from hfrecon.fusion import RULES
    except ImportError:  # fusion not merged yet: the same rule, a log-odds sum
        lo = np.log(np.clip(hilbert, 1e-6, 1 - 1e-6) / np.clip(1 - hilbert, 1e-6, 1))
        lm = np.log(np.clip(mirrored, 1e-6, 1 - 1e-6) / np.clip(1 - mirrored, 1e-6, 1))
        return (1 / (1 + np.exp(-(lo + lm)))).astype(np.float32)
    return np.asarray(RULES["poe"]({"hilbert": hilbert, "mirror": mirrored}), np.float32)


def _side_pass(mesh):
    spec = grid_spec()
    a = truth_arrays(mesh=mesh)
    truth = E.Truth(
        Mesh(a["target_vertices"], a["target_faces"]),
        Mesh(a["seabed_vertices"], a["seabed_faces"]),
        a["surface_points"], a["seen"], a["T_world_target"], a["target_size"],
    )  # fmt: skip
    hilbert = band_grid(spec, mesh=mesh)
    hilbert[spec.centres()[:, 1].reshape(spec.shape) > CENTRE[1]] = 0.5  # never seen: unknown
    return spec, E.TruthIndex.build(truth), hilbert


def _surface(grid, spec, index):
    mesh = E.extract_surface(grid, spec, target_mask(spec), E.LEVEL, MESHER)
    return E.surface_metrics(mesh, index, tau=0.1, spacing=0.05)


def _mirror_fused(spec, hilbert, normal=(0.0, 1.0, 0.0), offset=0.0):
    target = TargetFrame.from_pose(CENTRE, (0.0, 0.0, 0.0), SIZE)
    return _fuse(
        hilbert,
        mirror.mirror_grid(
            GridMap(spec, hilbert), spec, target, normal, offset, seabed_clearance=None
        ),
    )


def test_mirror_completes_the_unseen_side_of_a_symmetric_target():
    spec, index, hilbert = _side_pass(box_mesh())
    h = _surface(hilbert, spec, index)
    m = _surface(_mirror_fused(spec, hilbert), spec, index)
    assert h["unseen"]["recall"] < 0.25 and m["unseen"]["recall"] > 0.85
    assert m["fscore"] > h["fscore"] + 0.1
    # the seen side is untouched but for the strip at the plane, where both halves now meet
    assert m["seen"]["recall"] >= h["seen"]["recall"] - 0.01


@pytest.mark.parametrize(
    "case, normal, offset",
    [
        ("asymmetric", (0.0, 1.0, 0.0), 0.0),
        ("tilted 5 deg", tuple(Rotation.from_euler("z", 5, degrees=True).apply([0, 1, 0])), 0.0),
        ("tilted 5 deg about x", tuple(Rotation.from_euler("x", 5, degrees=True).apply([0, 1, 0])),
         0.0),
        ("offset 0.2 m", (0.0, 1.0, 0.0), 0.2),
    ],
)  # fmt: skip
def test_wrong_plane_or_asymmetric_target_costs_at_most_the_margin(case, normal, offset):
    mesh = asymmetric_mesh() if case == "asymmetric" else box_mesh()
    spec, index, hilbert = _side_pass(mesh)
    h = _surface(hilbert, spec, index)
    m = _surface(_mirror_fused(spec, hilbert, normal, offset), spec, index)
    assert m["fscore"] >= h["fscore"] - MARGIN_F, case
    assert m["seen"]["recall"] >= h["seen"]["recall"] - MARGIN_F, case


class _Seabed:
    """A Hilbert-map stand-in that saw only a flat seabed at z = 0.3 (0.5 far below/above)."""

    def query(self, points):
        return 0.5 + 0.45 * np.exp(-((points[:, 2] - 0.3) ** 2) / 0.02)


def test_seabed_height_from_the_map_around_the_box():
    target = TargetFrame.from_pose((2.0, 1.0, 1.5), (0.0, 0.0, 30.0), (6.0, 4.0, 2.0))
    assert mirror.seabed_height(_Seabed(), target, 0.1) == pytest.approx(0.3, abs=0.05)
    unknown = cast(OccupancyQuery, type("U", (), {"query": lambda self, p: np.full(len(p), 0.5)})())
    assert mirror.seabed_height(unknown, target, 0.1) is None


def test_seabed_clearance_removes_the_phantom_seabed_of_a_rolled_target():
    target = TargetFrame.from_pose((0.0, 0.0, 1.3), (10.0, 0.0, 0.0), (6.0, 4.0, 2.0))
    spec = GridSpec(np.array([-3.0, -2.0, 0.3]), 0.1, (61, 41, 21))
    z = spec.centres()[:, 2].reshape(spec.shape)
    plain = mirror.mirror_grid(_Seabed(), spec, target, (0, 1, 0), 0.0, seabed_clearance=None)
    # the plane is rolled 10 deg: the seabed's mirror image is a sheet tilted 20 deg
    assert plain[z > 0.8].max() > 0.9
    clipped = mirror.mirror_grid(_Seabed(), spec, target, (0, 1, 0), 0.0, seabed_clearance=0.4)
    assert clipped.max() < 0.501  # only the fake map's Gaussian tail is left
    assert np.all(clipped[z < 0.7] == 0.5)


def test_poe_x_prior_rule_combines_observations_then_masks_with_the_prior():
    from hfrecon.fusion import RULES, poe, product

    h = np.array([0.5, 0.9, 0.2, 0.5])
    m = np.array([0.8, 0.5, 0.8, 0.5])
    g = np.array([0.5, 0.5, 1.0, 0.2])
    rule = RULES["poe_x_prior"]
    got = rule({"hilbert": h, "mirror": m, "prior": g})
    lo = np.log(h / (1 - h)) + np.log(m / (1 - m))
    np.testing.assert_allclose(got, g / (1 + np.exp(-lo)), rtol=1e-9)
    np.testing.assert_allclose(got[0], 0.4)  # unknown Hilbert: the mirror's 0.8, times P_g 0.5
    hp = {"hilbert": h, "prior": g}
    np.testing.assert_allclose(rule(hp), product(hp))  # no mirror: the seed's product
    hm = {"hilbert": h, "mirror": m}
    np.testing.assert_allclose(rule(hm), poe(hm))  # no prior: poe


# --- the lattice flip (issue 18): P_m from the Hilbert grid already queried -------------------


class _Smooth:
    """An analytic map with no symmetry of its own, so a wrong flip cannot pass."""

    def query(self, points):
        x, y, z = points[:, 0], points[:, 1], points[:, 2]
        return 0.5 + 0.4 * np.sin(1.3 * x + 0.2) * np.cos(0.7 * y - 0.4) * np.exp(-0.1 * z * z)


def _workspace_grid(target, resolution=0.1, pad=1):
    from hfrecon.workspace import Workspace

    ws = Workspace(target=target, resolution=resolution, margin=0.3, scene_padding=pad * 0.1)
    ws.observe(np.array(ws.bounds[0])[None] + 1e-6)  # the whole padded workspace is seen
    ws.observe(np.array(ws.bounds[1])[None] - 1e-6)
    return ws, ws.spec()


@pytest.mark.parametrize(
    "rpy, normal, offset, clearance",
    [
        ((0.0, 0.0, 0.0), (0.0, 1.0, 0.0), 0.0, None),  # the aircraft default
        ((0.0, 0.0, 90.0), (0.0, 1.0, 0.0), 0.0, None),  # plane normal = world x
        ((0.0, 0.0, 180.0), (0.0, 1.0, 0.0), 0.15, 0.4),  # offset: some images leave the grid
        ((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), 0.05, 0.2),  # a horizontal plane (z flipped)
    ],
)
def test_flip_equals_the_query_of_the_mirrored_centres(rpy, normal, offset, clearance):
    target = TargetFrame.from_pose((1.0, -2.0, 0.8), rpy, (3.0, 2.0, 1.2))
    ws, spec = _workspace_grid(target)
    sl = ws.target_slices(spec)
    M = mirror.reflection(target, normal, offset)
    assert mirror.lattice_flip(M, spec) is not None
    fake = _Smooth()
    grid = fake.query(spec.centres()).reshape(spec.shape).astype(np.float32)
    expert = mirror.Mirror(seabed_clearance=clearance)
    flipped = expert.from_grid(fake, grid, spec, sl, target, np.asarray(normal), offset)
    queried = expert(fake, ws.target_spec(), target, np.asarray(normal), offset)
    assert flipped.shape == ws.target_shape() and flipped.dtype == np.float32
    np.testing.assert_allclose(flipped, queried, atol=1e-6)
    assert np.abs(flipped - 0.5).max() > 0.1  # the map carries information there


def test_flip_of_a_real_hilbert_map_is_bit_identical_to_todays_mirror():
    from hfrecon.config import HilbertConfig
    from hfrecon.mapping.hilbert import HilbertMap

    target = TargetFrame.from_pose((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (2.0, 1.4, 1.0))
    ws, spec = _workspace_grid(target)
    hm = HilbertMap.from_config(HilbertConfig(), seed=0)
    rng = np.random.default_rng(0)
    hits = np.column_stack([rng.uniform(-1, 1, 400), rng.uniform(-0.7, 0, 400), np.zeros(400)])
    hm.update(np.array([0.0, -4.0, 1.0]), hits)
    grid = np.asarray(hm.query_grid(spec), np.float32)
    expert = mirror.Mirror(seabed_clearance=None)
    flipped = expert.from_grid(hm, grid, spec, ws.target_slices(spec), target, np.eye(3)[1], 0.0)
    queried = expert(hm, ws.target_spec(), target, np.eye(3)[1], 0.0)
    np.testing.assert_allclose(flipped, queried, atol=1e-6)
    assert flipped.max() > 0.6  # the mirrored hits


@pytest.mark.parametrize(
    "rpy, offset, flips",
    [
        ((0.0, 0.0, 30.0), 0.0, False),  # the plane's normal is no world axis
        ((0.0, 0.0, 0.0), 0.025, False),  # between a cell centre and a cell boundary
        ((0.0, 0.0, 0.0), 0.05, True),  # on a cell boundary: image of centre i is centre m - i
    ],
)
def test_planes_that_are_no_lattice_plane_take_the_query(rpy, offset, flips):
    target = TargetFrame.from_pose((1.0, -2.0, 0.8), rpy, (3.0, 2.0, 1.2))
    ws, spec = _workspace_grid(target)
    M = mirror.reflection(target, (0.0, 1.0, 0.0), offset)
    assert (mirror.lattice_flip(M, spec) is not None) is flips
    fake = _Smooth()
    grid = fake.query(spec.centres()).reshape(spec.shape).astype(np.float32)
    expert = mirror.Mirror(seabed_clearance=None)
    got = expert.from_grid(fake, grid, spec, ws.target_slices(spec), target, np.eye(3)[1], offset)
    want = expert(fake, ws.target_spec(), target, np.eye(3)[1], offset)
    np.testing.assert_allclose(got, want, atol=1e-6)
