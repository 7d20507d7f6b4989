"""The mirror's seabed height from the measured hits (issue 16, ninth pass; hfrecon/mapping/
seabed_hits.py, `mirror.seabed_source = "hits"`): it reads the seabed, not a target standing on
it, in the box's own frame, whatever the frame order, and it does not move when the map's shell
does (`hilbert.seabed_free_*`)."""

import numpy as np
import pytest

from hfrecon import mirror
from hfrecon.config import HilbertConfig, load_config
from hfrecon.geometry import TargetFrame
from hfrecon.mapping import HilbertMap, Params
from hfrecon.mapping.seabed_hits import SeabedHits
from hfrecon.types import GridSpec

SEABED_Z = -0.4


def _frames(target: TargetFrame, n_frames=6, noise=0.15, slope=0.0, seed=3):
    """A sonar 4 m above a noisy seabed (z = SEABED_Z + slope * x) with a box standing on it
    (its top 1 m up): world hits seen from above, range noise along each ray."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n_frames):
        origin = np.array([-6.0 + 2 * k, 0.0, SEABED_Z + 4.0])
        xy = rng.uniform(-8, 8, (5000, 2))
        bed = np.column_stack([xy, SEABED_Z + slope * xy[:, 0]])
        bed = bed[~target.inside(bed + [0, 0, 0.5])]
        box = target.to_world(rng.uniform(-0.5, 0.5, (1500, 3)) * target.size)
        pts = np.concatenate([bed, box])
        d = pts - origin
        pts = pts + d / np.linalg.norm(d, axis=1, keepdims=True) * rng.normal(0, noise, (len(d), 1))
        out.append((origin, pts))
    return out


TARGET = TargetFrame.from_pose((1.0, 0.5, SEABED_Z + 0.5), (0.0, 0.0, 30.0), (4.0, 2.0, 1.0))


def test_the_height_is_the_seabed_not_the_box():
    sb = SeabedHits()
    assert sb.height(TARGET) is None
    for _, pts in _frames(TARGET):
        sb.observe(pts)
    z = sb.height(TARGET)
    assert z is not None and abs(z - SEABED_Z) < 0.05
    low = sb.height(TARGET, 0.2)
    assert low is not None and low < z - 0.05  # a lower quantile of the noisy seabed's hits


def test_a_rolled_box_and_a_sloping_seabed_read_the_ring_around_the_box():
    target = TargetFrame.from_pose((0.0, 0.0, SEABED_Z + 0.5), (20.0, 0.0, 60.0), (4.0, 2.0, 1.0))
    sb = SeabedHits()
    for _, pts in _frames(target, slope=0.1, noise=0.05):
        sb.observe(pts)
    z = sb.height(target)
    assert z is not None and abs(z - SEABED_Z) < 0.06  # the ring is centred on the box


def test_the_height_does_not_depend_on_the_order_of_the_hits():
    frames = _frames(TARGET)
    a, b = SeabedHits(), SeabedHits()
    for _, pts in frames:
        a.observe(pts)
    allpts = np.concatenate([p for _, p in frames])
    for part in np.array_split(allpts[np.random.default_rng(0).permutation(len(allpts))], 7):
        b.observe(part)
    assert a.hits == b.hits == len(allpts)
    assert a.height(TARGET) == b.height(TARGET)
    assert a.height(TARGET, 0.3) == b.height(TARGET, 0.3)


def test_too_few_seabed_tiles_around_the_box_is_none():
    sb = SeabedHits()
    sb.observe(np.array([[TARGET.to_world(np.array([[3.0, 0.0, 0.0]]))[0, 0], 0.0, SEABED_Z]] * 50))
    assert sb.height(TARGET) is None  # one tile of the ring only
    sb.observe(np.zeros((0, 3)))
    assert sb.hits == 50


def _map(per_hit):
    params = Params.from_config(HilbertConfig(), seabed_free_per_hit=per_hit)
    hm = HilbertMap(params, seed=0, seabed_hits=True)
    for origin, pts in _frames(TARGET, n_frames=3):
        hm.update(origin, pts)
    return hm


def test_the_map_counts_every_hit_and_the_seabed_free_samples_do_not_move_it(tmp_path):
    off, on = _map(0.0), _map(2.0)
    z = mirror.seabed_from_hits(off, TARGET)
    assert z is not None and z == mirror.seabed_from_hits(on, TARGET)
    assert off.seabed_hits is not None
    assert off.seabed_hits.hits == sum(len(p) for _, p in _frames(TARGET, n_frames=3))
    back = HilbertMap.load(off.save(tmp_path / "m.npz"))
    assert mirror.seabed_from_hits(back, TARGET) == z
    assert np.array_equal(back.query(np.zeros((4, 3))), off.query(np.zeros((4, 3))))
    # a state written without the histogram loads without it: the mirror then reads the map
    s = dict(np.load(tmp_path / "m.npz"))
    for k in ("seabed_hit_keys", "seabed_hit_counts"):
        s.pop(k)
    np.savez(tmp_path / "old.npz", **s)
    assert mirror.seabed_from_hits(HilbertMap.load(tmp_path / "old.npz"), TARGET) is None


class _Shell:
    """A map stand-in whose shell reads the seabed at z = 0.1, with hits of a seabed at -0.2."""

    def __init__(self, with_hits=True):
        self.seabed_hits = SeabedHits() if with_hits else None
        if self.seabed_hits is not None:
            xy = np.random.default_rng(1).uniform(-6, 6, (20000, 2))
            self.seabed_hits.observe(np.column_stack([xy, np.full(len(xy), -0.2)]))

    def query(self, points):
        return 0.5 + 0.45 * np.exp(-((points[:, 2] - 0.1) ** 2) / 0.02)


@pytest.mark.parametrize("source,with_hits,expect", [
    ("map", True, 0.1), ("hits", True, -0.2), ("hits", False, 0.1),
])  # fmt: skip
def test_the_mirror_reads_the_seabed_from_its_source(source, with_hits, expect):
    target = TargetFrame.from_pose((0.0, 0.0, 0.8), (0.0, 0.0, 0.0), (4.0, 2.0, 1.0))
    expert = mirror.Mirror(seabed_clearance=0.3, seabed_source=source)
    z = expert.seabed(_Shell(with_hits), target, 0.1)
    assert z is not None and z == pytest.approx(expect, abs=0.05)
    spec = GridSpec(np.array([-2.0, -1.0, -0.5]), 0.1, (41, 21, 21))
    g = expert(_Shell(with_hits), spec, target, np.array([0.0, 1.0, 0.0]), 0.0)
    zc = spec.centres()[:, 2].reshape(spec.shape)
    floor = z + 0.3
    assert np.all(g[zc < floor - 1e-6] == 0.5) and np.any(g[zc > floor + 0.05] != 0.5)


def test_the_config_default_is_the_map_and_hits_is_a_choice():
    cfg = load_config()
    assert cfg.mirror.seabed_source == "map" and cfg.mirror.seabed_quantile == 0.5
    e = mirror.Mirror.from_config(load_config(overrides=["mirror.seabed_source=hits"]).mirror)
    assert e.seabed_source == "hits"
    from hfrecon.errors import ConfigError

    with pytest.raises(ConfigError):
        load_config(overrides=["mirror.seabed_source=shell"])
    with pytest.raises(ConfigError):
        load_config(overrides=["mirror.seabed_quantile=1.5"])


def test_hull_floor_keeps_walls_that_stand_on_the_seabed_only():
    spec = GridSpec(np.array([0.0, 0.0, 0.05]), 0.1, (30, 5, 15))  # z 0.05 .. 1.45
    z = spec.origin[2] + 0.1 * np.arange(15)
    p = np.full(spec.shape, 0.3, np.float32)
    p[5] = 0.9  # a wall from the seabed up
    p[15][:, z < 0.2] = 0.9  # a seabed shell under a belly that starts at 0.6 m
    p[15][:, z > 0.6] = 0.9
    for k in range(len(z)):  # a hull that curves in by one cell a layer down to the seabed
        p[25 - max(0, 8 - k), :, k] = 0.9
    out = mirror.hull_floor(p, spec, low=0.15, floor=0.4)
    band = (z >= 0.15) & (z < 0.4)
    assert np.all(out[5][:, band] == 0.9) and np.all(out[5][:, z < 0.15] == 0.5)
    assert np.all(out[15][:, z < 0.4] == 0.5) and np.all(out[15][:, z > 0.6] == 0.9)
    for k in np.flatnonzero(band):
        assert np.all(out[25 - max(0, 8 - k), :, k] == 0.9)
    assert np.all(out[:, :, z < 0.4][p[:, :, z < 0.4] < 0.6] == 0.5)
    assert np.array_equal(out[:, :, z >= 0.4], p[:, :, z >= 0.4])


def test_the_mirror_with_hull_clearance_is_the_plain_floor_plus_the_kept_walls():
    from hfrecon.workspace import Workspace

    target = TargetFrame.from_pose((0.0, 0.0, 0.8), (0.0, 0.0, 0.0), (4.0, 2.0, 1.2))
    cfg = load_config()
    ws = Workspace.from_config(target, cfg.workspace)
    spec = ws.target_spec()
    sl = ws.target_slices(spec)
    shell = _Shell()
    grid = shell.query(spec.centres()).reshape(spec.shape).astype(np.float32)
    normal = np.array([0.0, 1.0, 0.0])
    plain = mirror.Mirror(seabed_clearance=0.4, seabed_source="hits")
    hull = mirror.Mirror(seabed_clearance=0.4, seabed_source="hits", hull_clearance=0.1)
    a = plain.from_grid(shell, grid, spec, sl, target, normal, 0.0)
    b = hull.from_grid(shell, grid, spec, sl, target, normal, 0.0)
    assert np.array_equal(a, b)  # a seabed shell only: no wall reaches the clearance


class _Wall(_Shell):
    """`_Shell` plus a wall standing on the seabed at target y = +0.5 (P 0.95 up to 1.5 m)."""

    def __init__(self, target):
        super().__init__()
        self.target = target

    def query(self, points):
        p = super().query(points)
        local = self.target.to_target(points)
        wall = (np.abs(local[:, 1] - 0.5) < 0.1) & (points[:, 2] > -0.2) & (points[:, 2] < 1.5)
        return np.where(wall, 0.95, p)


@pytest.mark.parametrize("yaw", [0.0, 30.0])  # a lattice flip and the query of the images
def test_hull_clearance_mirrors_a_wall_down_to_the_seabed(yaw):
    from hfrecon.workspace import Workspace

    target = TargetFrame.from_pose((0.0, 0.0, 0.4), (0.0, 0.0, yaw), (3.0, 2.0, 1.2))
    ws = Workspace.from_config(target, load_config().workspace)
    spec = ws.target_spec()
    wall = _Wall(target)
    normal = np.array([0.0, 1.0, 0.0])
    out = {}
    for hull in (None, 0.1):
        e = mirror.Mirror(seabed_clearance=0.4, seabed_source="hits", hull_clearance=hull)
        out[hull] = e(wall, spec, target, normal, 0.0)
    c = spec.centres()
    local = target.to_target(c).reshape(*spec.shape, 3)
    z = c[:, 2].reshape(spec.shape)
    image = np.abs(local[..., 1] + 0.5) < 0.05  # the wall's mirror image at y = -0.5
    band = image & (z > -0.2 + 0.1 + 0.05) & (z < -0.2 + 0.4 - 0.05)
    assert band.sum() > 20
    assert np.all(out[None][band] == 0.5)  # the plain floor: not mirrored
    assert np.all(out[0.1][band] > 0.9)  # the wall continues down to the hull clearance
    # the seabed shell elsewhere stays unmirrored: the run spreads by <= 1 cell a layer, and
    # from the first layer under `floor` + HULL_RISE (0.43 m) to the seabed there are 5 (a
    # diagonal cell of the world grid is 1.42 cells across a wall at 30 deg)
    away = (z < 0.2 - 0.05) & ~(np.abs(local[..., 1] + 0.5) < 0.1 + 0.5 * 1.42 + 0.01)
    assert np.all(out[0.1][away] == 0.5) and np.any(out[0.1][z < 0.15] != 0.5)


def test_hull_rolled_follows_the_wall_of_a_rolled_target_but_not_the_seabed_image():
    from hfrecon.workspace import Workspace

    target = TargetFrame.from_pose((0.0, 0.0, 0.4), (8.0, 0.0, 0.0), (3.0, 2.0, 1.2))
    ws = Workspace.from_config(target, load_config().workspace)
    spec = ws.target_spec()
    wall = _Wall(target)
    normal = np.array([0.0, 1.0, 0.0])
    out = {}
    for rolled in (False, True):
        e = mirror.Mirror(
            seabed_clearance=0.4, seabed_source="hits", hull_clearance=0.1, hull_rolled=rolled
        )
        out[rolled] = e(wall, spec, target, normal, 0.0)
    plain = mirror.Mirror(seabed_clearance=0.4, seabed_source="hits")(
        wall, spec, target, normal, 0.0
    )
    np.testing.assert_array_equal(out[False], plain)  # off for a rolled plane: the plain floor
    c = spec.centres()
    M = mirror.reflection(target, normal, 0.0)
    src_z = (c @ M[2, :3] + M[2, 3]).reshape(spec.shape)
    z = c[:, 2].reshape(spec.shape)
    kept = (out[True] != 0.5) & (plain == 0.5)
    assert kept.sum() > 20  # the wall's image below the floor
    assert np.all(np.minimum(z, src_z)[kept] >= -0.175 + 0.1 - 1e-6)  # never below `low`
    local = target.to_target(c).reshape(*spec.shape, 3)
    near = np.abs(local[..., 1] + 0.5) < 0.1 + 0.5 * 1.42 + 0.01
    assert np.all(near[kept])  # only at the wall's image (and its foot)


def test_a_map_keeps_the_hit_histogram_only_when_asked(tmp_path):
    plain = HilbertMap(Params.from_config(HilbertConfig()), seed=0)
    for origin, pts in _frames(TARGET, n_frames=2):
        plain.update(origin, pts)
    assert plain.seabed_hits is None and mirror.seabed_from_hits(plain, TARGET) is None
    saved = dict(np.load(plain.save(tmp_path / "plain.npz")))
    assert "seabed_hit_keys" not in saved
    assert HilbertMap.load(tmp_path / "plain.npz").seabed_hits is None
    kept = _map(0.0)
    assert HilbertMap.load(kept.save(tmp_path / "kept.npz")).seabed_hits is not None


def test_the_pipeline_asks_its_map_for_the_histogram_only_for_the_hits_seabed():
    from hfrecon.pipeline import ReconPipeline

    box = [
        "target.center=[0,0,0.8]",
        "target.size=[4,2,1.2]",
        'fusion.experts=["hilbert", "mirror"]',
    ]
    plain = ReconPipeline.from_config(load_config(overrides=box))
    hits = ReconPipeline.from_config(load_config(overrides=[*box, "mirror.seabed_source=hits"]))
    assert getattr(plain.hilbert, "seabed_hits", 0) is None
    assert getattr(hits.hilbert, "seabed_hits", None) is not None
