"""The simulated scene: a target mesh posed on a seabed like a wreck (tilted, partly buried)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hfrecon.geometry import make_T, rpy_matrix, transform_points
from hfrecon.types import Mesh


@dataclass(frozen=True)
class Scene:
    """The target in the world and in its own frame, the seabed, and the target's a-priori box."""

    target_world: Mesh
    target_local: Mesh  # in the target frame (x fwd, y port, z up, centred on its box)
    seabed: Mesh | None
    T_world_target: np.ndarray  # (4, 4)
    target_size: np.ndarray  # (3,) full box extent in the target frame

    @property
    def center(self) -> np.ndarray:
        """Target box centre in the world, (3,)."""
        return self.T_world_target[:3, 3]


def seabed_height(xy: np.ndarray, roughness: float, seed: int) -> np.ndarray:
    """Smooth seeded seabed heights z(x, y) (std about `roughness`) at (N, 2) points."""
    if roughness == 0:
        return np.zeros(len(xy))
    rng = np.random.default_rng([seed, 7919])
    n = 12
    wavelength = rng.uniform(6.0, 30.0, n)  # gentle bumps, tens of metres
    theta = rng.uniform(0, 2 * np.pi, n)
    phase = rng.uniform(0, 2 * np.pi, n)
    k = (2 * np.pi / wavelength)[:, None] * np.stack([np.cos(theta), np.sin(theta)], 1)
    # a sum of n unit-amplitude cosines has std sqrt(n / 2)
    z = np.cos(xy @ k.T + phase).sum(1)
    return z * roughness / np.sqrt(n / 2)


def make_seabed(size: float, resolution: float, roughness: float, seed: int) -> Mesh:
    """A square height-field seabed centred on the world origin, mean height 0."""
    n = max(2, int(round(size / resolution)) + 1)
    axis = np.linspace(-size / 2, size / 2, n)
    gx, gy = np.meshgrid(axis, axis, indexing="ij")
    xy = np.stack([gx.ravel(), gy.ravel()], 1)
    v = np.column_stack([xy, seabed_height(xy, roughness, seed)])
    i, j = np.meshgrid(np.arange(n - 1), np.arange(n - 1), indexing="ij")
    a = (i * n + j).ravel()
    b, c, d = a + n, a + 1, a + n + 1
    # counter-clockwise seen from above, so the normals point up
    faces = np.concatenate([np.stack([a, b, d], 1), np.stack([a, d, c], 1)])
    return Mesh(v, faces.astype(np.int64))


def place_target(
    target_local: Mesh,
    *,
    yaw_deg: float = 0.0,
    roll_deg: float = 0.0,
    pitch_deg: float = 0.0,
    burial: float = 0.0,
    seabed: Mesh | None = None,
    ground_height: float = 0.0,
) -> Scene:
    """Pose a target-frame mesh so its lowest point lies `burial` below the ground at the world
    origin (horizontal position 0, 0), rotated by roll/pitch/yaw."""
    used = np.unique(target_local.faces)
    lo, hi = target_local.vertices[used].min(0), target_local.vertices[used].max(0)
    size = hi - lo
    R = rpy_matrix([roll_deg, pitch_deg, yaw_deg])
    box_centre = 0.5 * (lo + hi)
    rotated = (target_local.vertices[used] - box_centre) @ R.T
    z = ground_height - burial - rotated[:, 2].min()
    # the target frame's origin is its box centre (TargetFrame convention)
    T_world_target = make_T(R, np.array([0.0, 0.0, z]))
    local = Mesh(target_local.vertices - box_centre, target_local.faces)
    world = Mesh(transform_points(T_world_target, local.vertices), local.faces)
    return Scene(world, local, seabed, T_world_target, size)


def build_scene(
    target_local: Mesh,
    *,
    yaw_deg: float = 0.0,
    roll_deg: float = 0.0,
    pitch_deg: float = 0.0,
    burial: float = 0.0,
    seabed: bool = True,
    seabed_size: float = 120.0,
    seabed_resolution: float = 1.0,
    seabed_roughness: float = 0.0,
    seed: int = 0,
) -> Scene:
    """Target (already in the target frame, e.g. from `hfrecon.meshes.load_target`) on a seabed."""
    bed = make_seabed(seabed_size, seabed_resolution, seabed_roughness, seed) if seabed else None
    ground = float(seabed_height(np.zeros((1, 2)), seabed_roughness, seed)[0]) if seabed else 0.0
    return place_target(
        target_local,
        yaw_deg=yaw_deg,
        roll_deg=roll_deg,
        pitch_deg=pitch_deg,
        burial=burial,
        seabed=bed,
        ground_height=ground,
    )


# --- named primitive targets (no mesh download needed: CI and the development suite) --------


def _loft(xs: np.ndarray, rings: list[np.ndarray]) -> Mesh:
    """A closed surface through cross-section rings (each (K, 2) in y-z, counter-clockwise seen
    from +x) at stations `xs`, capped at both ends by a fan around the ring's centroid."""
    k = len(rings[0])
    verts = [np.column_stack([np.full(k, x), r]) for x, r in zip(xs, rings, strict=True)]
    v = np.concatenate(verts + [[[xs[0], *rings[0].mean(0)]], [[xs[-1], *rings[-1].mean(0)]]])
    faces = []
    j = np.arange(k)
    jn = (j + 1) % k
    for s in range(len(xs) - 1):
        a, b = s * k + j, (s + 1) * k + j
        c, d = s * k + jn, (s + 1) * k + jn
        faces += [np.stack([a, c, d], 1), np.stack([a, d, b], 1)]
    first, last = len(v) - 2, len(v) - 1
    faces.append(np.stack([np.full(k, first), jn, j], 1))
    tail = (len(xs) - 1) * k
    faces.append(np.stack([np.full(k, last), tail + j, tail + jn], 1))
    return Mesh(v.astype(float), np.concatenate(faces).astype(np.int64))


def _box(lo, hi) -> Mesh:
    """An axis-aligned closed box (12 outward-facing triangles)."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    corners = np.array([[(hi if (i >> a) & 1 else lo)[a] for a in range(3)] for i in range(8)])
    quads = [(0, 2, 3, 1), (4, 5, 7, 6), (0, 1, 5, 4), (2, 6, 7, 3), (0, 4, 6, 2), (1, 3, 7, 5)]
    faces = [f for q in quads for f in ((q[0], q[1], q[2]), (q[0], q[2], q[3]))]
    return Mesh(corners, np.asarray(faces, np.int64))


def _merge(parts: list[Mesh]) -> Mesh:
    offsets = np.cumsum([0] + [len(p.vertices) for p in parts[:-1]])
    return Mesh(
        np.concatenate([p.vertices for p in parts]),
        np.concatenate([p.faces + o for p, o in zip(parts, offsets, strict=True)]),
    )


def _vertical_cylinder(x: float, y: float, radius: float, z0: float, z1: float) -> Mesh:
    a = np.linspace(0, 2 * np.pi, 17)[:-1]
    ring = np.column_stack([radius * np.cos(a), radius * np.sin(a)])
    c = _loft(np.array([z0, z1]), [ring, ring])
    # lofted along x: (station, ring y, ring z) -> (ring y + x, ring z + y, station)
    return Mesh(c.vertices[:, [1, 2, 0]] + [x, y, 0.0], c.faces)


def ship_hull() -> Mesh:
    """A small ship, length 1 along x (bow at +x), symmetric about y = 0: a lofted hull whose
    beam and draught taper to a sharp bow and a narrower transom, a cambered deck, a deckhouse
    aft of midships with a bridge on it, and a funnel."""
    xs = np.linspace(-0.5, 0.5, 25)
    u = xs + 0.5  # 0 at the stern, 1 at the bow
    beam = 0.16 * np.sqrt(np.clip(np.where(u > 0.6, (1 - u) / 0.4, 1.0), 0.01, 1.0))
    beam *= np.where(u < 0.1, 0.85 + 1.5 * u, 1.0)
    draught = 0.07 * np.where(u > 0.75, 0.6 + 0.4 * (1 - u) / 0.25, 1.0)
    freeboard = 0.03
    t = np.linspace(0, np.pi, 13)
    rings = []
    for b, d in zip(beam, draught, strict=True):
        side = np.column_stack(
            [b / 2 * np.cos(t), -d * np.sin(t)]
        )  # port waterline round to starboard
        deck = np.array([[-b / 2, freeboard], [0.0, freeboard + 0.006], [b / 2, freeboard]])
        rings.append(np.concatenate([side, deck]))
    hull = _loft(xs, rings)
    house = _box([-0.28, -0.055, freeboard], [-0.08, 0.055, 0.11])
    bridge = _box([-0.13, -0.07, 0.11], [-0.07, 0.07, 0.145])
    funnel = _vertical_cylinder(-0.22, 0.0, 0.025, 0.11, 0.2)
    return _merge([hull, house, bridge, funnel])


def box_structure() -> Mesh:
    """A box-like subsea structure, length 1 along x, symmetric about y = 0: a frame of four legs
    on mud mats carrying a closed box (a manifold), a smaller box on its top and a pipe stub
    out of its forward face."""
    parts = [_box([-0.5, -0.3, 0.12], [0.35, 0.3, 0.42])]
    for x in (-0.45, 0.3):
        for y in (-0.25, 0.25):
            parts.append(_box([x - 0.04, y - 0.04, 0.02], [x + 0.04, y + 0.04, 0.12]))
            parts.append(_box([x - 0.08, y - 0.08, 0.0], [x + 0.08, y + 0.08, 0.02]))
    parts.append(_box([-0.25, -0.15, 0.42], [0.05, 0.15, 0.55]))
    a = np.linspace(0, 2 * np.pi, 17)[:-1]
    ring = np.column_stack([0.05 * np.cos(a), 0.05 * np.sin(a) + 0.27])
    parts.append(_loft(np.array([0.35, 0.5]), [ring, ring]))
    return _merge(parts)


def _ring(radius_y: float, radius_z: float, z0: float = 0.0, n: int = 16) -> np.ndarray:
    """An elliptic cross-section ring in y-z, counter-clockwise seen from +x, symmetric about
    y = 0 (every point's mirror image is on it: the angles are k * 2 pi / n, n even)."""
    a = np.arange(n) * (2 * np.pi / n)
    return np.column_stack([radius_y * np.cos(a), radius_z * np.sin(a) + z0])


def tug_boat() -> Mesh:
    """A tug / trawler, length 1 along x (bow at +x), symmetric about y = 0: short and beamy
    (beam 0.34, unlike ship_hull's 0.16), a deep round bilge, the sheer rising to the bow, a
    tall deckhouse forward of midships with a wheelhouse on it, and a mast."""
    xs = np.linspace(-0.5, 0.5, 21)
    u = xs + 0.5  # 0 at the stern, 1 at the bow
    beam = 0.34 * np.sqrt(np.clip(np.where(u > 0.55, (1 - u) / 0.45, 1.0), 0.02, 1.0))
    beam *= np.where(u < 0.15, 0.8 + 4 / 3 * u, 1.0)  # a round, full stern
    draught = 0.14 * np.where(u > 0.7, 0.5 + 0.5 * (1 - u) / 0.3, 1.0)
    sheer = 0.06 + 0.08 * u**2  # the deck rises to the bow
    t = np.linspace(0, np.pi, 13)
    rings = []
    for b, d, f in zip(beam, draught, sheer, strict=True):
        side = np.column_stack([b / 2 * np.cos(t), -d * np.sin(t)])
        deck = np.array([[-b / 2, f], [b / 2, f]])
        rings.append(np.concatenate([side, deck])[::-1])  # outward faces (volume > 0)
    hull = _loft(xs, rings)
    house = _box([-0.05, -0.11, 0.05], [0.22, 0.11, 0.22])
    wheel = _box([0.02, -0.09, 0.22], [0.2, 0.09, 0.3])
    mast = _vertical_cylinder(0.1, 0.0, 0.012, 0.3, 0.52)
    winch = _box([-0.38, -0.06, 0.05], [-0.28, 0.06, 0.11])
    return _merge([hull, house, wheel, mast, winch])


def barge() -> Mesh:
    """A deck barge, length 1 along x, symmetric about y = 0: a flat box hull (beam 0.3,
    depth 0.08) whose bottom rakes up over the last 15 % at both ends (a raked bow and stern),
    flat decks and vertical sides, with a low coaming box amidships."""
    xs = np.array([-0.5, -0.35, 0.35, 0.5])
    bottom = np.array([-0.02, -0.08, -0.08, -0.03])
    half = 0.15
    rings = [np.array([[half, b], [half, 0.0], [-half, 0.0], [-half, b]]) for b in bottom]
    hull = _loft(xs, rings)
    coaming = _box([-0.25, -0.1, 0.0], [0.25, 0.1, 0.035])
    return _merge([hull, coaming])


def domed_cylinder() -> Mesh:
    """A horizontal cylinder with domed (half-ellipsoid) ends, length 1 along x, symmetric about
    y = 0: a tank, a pipe section or a submarine-like body (radius 0.09, domes 0.12 long), resting
    on two saddles."""
    radius, dome = 0.09, 0.12
    cap = np.linspace(0.0, 1.0, 7)[1:]  # the dome's stations, 0 at the tip excluded
    x_dome = dome * (1 - cap)  # distance in from the cylinder's end
    xs = np.concatenate([-(0.5 - dome) - x_dome, (0.5 - dome) + x_dome[::-1]])
    r = radius * np.sqrt(1 - (1 - cap) ** 2)
    radii = np.concatenate([r, r[::-1]])
    # the tips: the first and last stations at +-0.5 with a tiny ring, so the caps close them
    xs = np.concatenate([[-0.5], xs, [0.5]])
    radii = np.concatenate([[0.01 * radius], radii, [0.01 * radius]])
    body = _loft(xs, [_ring(q, q, z0=radius + 0.04) for q in radii])
    saddles = [_box([x - 0.03, -0.07, 0.0], [x + 0.03, 0.07, 0.07]) for x in (-0.22, 0.22)]
    return _merge([body, *saddles])


def container_pile() -> Mesh:
    """A pile of shipping containers, length 1 along x, symmetric about y = 0: two rows of two
    (each 0.48 x 0.2 x 0.2, a gap of 0.04 between them) with one on top, crosswise at one end,
    and one lengthwise in the middle: sharp edges, flat faces and hollows a hull never has."""
    size = np.array([0.48, 0.2, 0.2])
    parts = []
    for x in (-0.26, 0.26):
        for y in (-0.12, 0.12):
            c = np.array([x, y, 0.1])
            parts.append(_box(c - size / 2, c + size / 2))
    parts.append(_box([-0.2, -0.1, 0.2], [0.28, 0.1, 0.4]))  # on top, lengthwise
    parts.append(_box([-0.5, -0.24, 0.2], [-0.3, 0.24, 0.4]))  # on top, crosswise at the stern
    return _merge(parts)


NAMED_TARGETS = {
    "ship-hull": ship_hull,
    "box-structure": box_structure,
    "tug-boat": tug_boat,
    "barge": barge,
    "domed-cylinder": domed_cylinder,
    "container-pile": container_pile,
}


def named_target(name: str | Path, length: float | None = None) -> Mesh | None:
    """The primitive target called `name` in the target frame, scaled to `length` along x, or
    None when `name` is no such target (or an existing file, which wins)."""
    from hfrecon.meshes import canonical_target

    builder = NAMED_TARGETS.get(str(name))
    if builder is None or Path(name).exists():
        return None
    return canonical_target(builder(), length)
