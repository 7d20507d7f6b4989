"""Small private stand-ins for the pipeline tests: a synthetic side pass past a sphere, a
voxel-hit 'Hilbert map' and an ellipsoid 'prior' with the contract's signatures."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hfrecon.geometry import make_T
from hfrecon.prior.gate import GateRange, PriorGate
from hfrecon.target_detect.fit import Detection
from hfrecon.types import Frame, GridSpec

SPHERE_R = 1.0


def side_pass(n_frames: int = 12, points: int = 300, seed: int = 0) -> list[Frame]:
    """A sensor sliding along x at y = -6 looking at a unit sphere at the origin (+ seabed)."""
    rng = np.random.default_rng(seed)
    frames = []
    for i in range(n_frames):
        origin = np.array([-3.0 + 6.0 * i / max(n_frames - 1, 1), -6.0, 0.5])
        d = rng.normal(size=(points, 3))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        d[:, 1] = -np.abs(d[:, 1])  # the side facing the sensor
        hits = SPHERE_R * d
        bed = np.c_[rng.uniform(-3, 3, 60), rng.uniform(-3, 0, 60), np.full(60, -1.2)]
        world = np.concatenate([hits, bed])
        T = make_T(np.eye(3), origin)
        frames.append(Frame(1_000_000_000 + i * 100_000_000, T, world - origin))
    return frames


class FakeHilbert:
    """Occupied (0.9) in voxels with a hit, unknown (0.5) elsewhere."""

    def __init__(self, voxel: float = 0.2) -> None:
        self.voxel = voxel
        self.keys: set[tuple[int, int, int]] = set()
        self.updates = 0

    @property
    def num_anchors(self) -> int:
        return len(self.keys)

    def update(self, origin_world, points_world) -> None:
        self.updates += 1
        self.keys.update(map(tuple, np.floor(points_world / self.voxel).astype(int).tolist()))

    def query(self, points) -> np.ndarray:
        k = np.floor(points / self.voxel).astype(int)
        return np.array([0.9 if tuple(x) in self.keys else 0.5 for x in k.tolist()])

    def query_grid(self, spec: GridSpec) -> np.ndarray:
        return self.query(spec.centres()).reshape(spec.shape).astype(np.float32)


@dataclass
class FakePrior:
    """P_g = 0.8 inside the unit sphere, 0.1 outside; records how often each method ran."""

    encodes: int = 0
    grids: int = 0

    def encode(self, points_world, target) -> np.ndarray:
        self.encodes += 1
        return np.r_[points_world.mean(axis=0), len(points_world)]

    def occupancy_grid(self, latent, spec: GridSpec, target) -> np.ndarray:
        self.grids += 1
        r = np.linalg.norm(spec.centres(), axis=1).reshape(spec.shape)
        return np.where(r <= SPHERE_R, 0.8, 0.1).astype(np.float32)

    def sample(self, latent, n, target, *, seed, temperature=1.0) -> np.ndarray:
        d = np.random.default_rng(seed).normal(size=(n, 3))
        return SPHERE_R * d / np.linalg.norm(d, axis=1, keepdims=True)


def grid_files(pipe, out: Path):
    """(the four files' paths: fused.npz, fused.ply, scene.ply, .mcap; the grid files' sink) of
    a run of `pipe` into the new folder `out`, as `process` makes them."""
    from hfrecon import final_mesh
    from hfrecon.io.sinks import GridFileSink

    out.mkdir()
    paths = [out / "t.fused.npz", out / "t.fused.ply", out / "t.scene.ply", out / "t.mcap"]
    mesher = final_mesh.for_files(pipe)
    return paths, GridFileSink(
        paths[0], paths[1], pipe.workspace, mesher=mesher, scene_ply_path=paths[2]
    )


def output_digests(folder: Path) -> dict[str, str]:
    """sha256 of every output file of a run folder but those that differ between equal runs (the
    .rrd holds a random recording id, the summary its timings)."""
    skip = (".rrd", ".summary.json", ".config.toml")
    return {
        p.name: hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.iterdir())
        if not p.name.endswith(skip)
    }


def fake_detection(yaw: float) -> Detection:
    """A detected 10 x 8 x 3 m box at heading `yaw` (deg) holding 500 random points."""
    pts = np.random.default_rng(0).normal(size=(500, 3))
    return Detection(center=(0.0, 0.0, 1.0), rpy_deg=(0.0, 0.0, yaw), size=(10.0, 8.0, 3.0),
                     seabed_normal=(0, 0, 1), seabed_offset=0.0, symmetry_normal_world=(0, 1, 0),
                     confidence={"nose_tail": 0.0}, counts={}, points=pts)  # fmt: skip


def fake_gate(zero: float = 0.0, full: float = 1.0) -> PriorGate:
    """A prior gate with a given calibrated range (weight 0 at `zero`, 1 at `full` nats/point)."""
    r = GateRange(zero=zero, full=full, quantiles={"0.5": 1.5}, views=10)
    return PriorGate(enabled=True, points=64, trim=0.1, encoder_points=1000, range_=r)


def assert_same_result(a, b) -> None:
    """Two pipeline results with the same grids and mesh, bit for bit."""
    assert a.grids is not None and b.grids is not None
    assert set(a.grids) == set(b.grids)
    for name, g in a.grids.items():
        np.testing.assert_array_equal(g, b.grids[name])
    assert a.mesh is not None and b.mesh is not None
    np.testing.assert_array_equal(a.mesh.vertices, b.mesh.vertices)
    np.testing.assert_array_equal(a.mesh.faces, b.mesh.faces)
