"""Target meshes: an AC3D (`.ac`) reader for FlightGear aircraft, any mesh open3d/trimesh reads,
and the canonical target frame (x forward, y left/port, z up, centred, scaled to a length)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hfrecon.errors import InputError
from hfrecon.types import Mesh

# FlightGear .ac models: x points aft, y up, z to the left (FlightGear's loader turns y-up files
# into its x-aft, y-right, z-up body frame). Rows map AC3D coordinates to the target frame.
R_TARGET_AC3D = np.array([[-1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]])


class _Ac3dParser:
    def __init__(self, path: Path):
        self.path = path
        try:
            self.lines = path.read_text(errors="replace").splitlines()
        except OSError as e:
            raise InputError(f"{path}: cannot read ({e.strerror})") from None
        self.i = 0
        self.vertices: list[np.ndarray] = []
        self.faces: list[np.ndarray] = []
        self.offset = 0

    def fail(self, what: str) -> InputError:
        return InputError(f"{self.path}:{self.i + 1}: not a valid AC3D file ({what})")

    def next_tokens(self) -> list[str]:
        while self.i < len(self.lines):
            tokens = self.lines[self.i].split()
            self.i += 1
            if tokens:
                return tokens
        raise self.fail("unexpected end of file")

    def parse(self) -> Mesh:
        if not self.lines or not self.lines[0].startswith("AC3D"):
            raise InputError(f"{self.path}: not an AC3D file (no 'AC3D' header)")
        self.i = 1
        while self.i < len(self.lines):
            tokens = self.lines[self.i].split()
            if tokens and tokens[0] == "OBJECT":
                self.object(np.eye(3), np.zeros(3))
            else:
                self.i += 1
        if not self.faces:
            raise InputError(f"{self.path}: AC3D file holds no polygons")
        return Mesh(np.concatenate(self.vertices), np.concatenate(self.faces).astype(np.int64))

    def object(self, R_parent: np.ndarray, t_parent: np.ndarray) -> None:
        tokens = self.next_tokens()
        if tokens[0] != "OBJECT":
            raise self.fail(f"expected OBJECT, got {tokens[0]!r}")
        R_local, t_local = np.eye(3), np.zeros(3)
        verts = np.zeros((0, 3))
        tris: list[list[int]] = []
        while True:
            tokens = self.next_tokens()
            key = tokens[0]
            if key == "rot":
                R_local = np.array(tokens[1:10], float).reshape(3, 3)
            elif key == "loc":
                t_local = np.array(tokens[1:4], float)
            elif key == "data":
                n = int(tokens[1])
                # the data block is n characters, possibly spread over several lines
                read = 0
                while read < n and self.i < len(self.lines):
                    read += len(self.lines[self.i]) + 1
                    self.i += 1
            elif key == "numvert":
                try:
                    verts = np.array([self.next_tokens()[:3] for _ in range(int(tokens[1]))], float)
                except ValueError:
                    raise self.fail("bad vertex") from None
                verts = verts.reshape(-1, 3)
            elif key == "numsurf":
                for _ in range(int(tokens[1])):
                    tris += self.surface(len(verts))
            elif key == "kids":
                # AC3D: a child's rot/loc are relative to its parent (rot applied, then loc)
                R = R_parent @ R_local
                t = R_parent @ t_local + t_parent
                if len(verts) and tris:
                    self.vertices.append(verts @ R.T + t)
                    self.faces.append(np.asarray(tris, np.int64) + self.offset)
                    self.offset += len(verts)
                for _ in range(int(tokens[1])):
                    if not self._more_objects():
                        break  # some exporters overstate 'kids'; keep what the file holds
                    self.object(R, t)
                return
            # name, texture, texrep, texoff, crease, url, subdiv, hidden, locked, folded: ignored

    def _more_objects(self) -> bool:
        while self.i < len(self.lines) and not self.lines[self.i].split():
            self.i += 1
        return self.i < len(self.lines)

    def surface(self, n_verts: int) -> list[list[int]]:
        tokens = self.next_tokens()
        if tokens[0] != "SURF":
            raise self.fail(f"expected SURF, got {tokens[0]!r}")
        kind = int(tokens[1], 0) & 0x0F
        refs: list[int] = []
        while True:
            tokens = self.next_tokens()
            if tokens[0] == "mat":
                continue
            if tokens[0] != "refs":
                raise self.fail(f"expected refs, got {tokens[0]!r}")
            n = int(tokens[1])
            for _ in range(n):
                refs.append(int(self.next_tokens()[0]))
            break
        if kind != 0 or len(refs) < 3:  # closed/open lines carry no surface
            return []
        if max(refs) >= n_verts:
            raise self.fail("vertex index out of range")
        return [[refs[0], refs[k], refs[k + 1]] for k in range(1, len(refs) - 1)]


def read_ac3d(path: str | Path) -> Mesh:
    """Read an AC3D file into one triangle mesh in the file's own coordinates (object transforms
    applied, polygons fan-triangulated, line surfaces dropped)."""
    return _Ac3dParser(Path(path)).parse()


def read_mesh(path: str | Path) -> Mesh:
    """Read `.ac` with the AC3D reader, anything else with trimesh (OBJ, PLY, STL, OFF, GLB...)."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such mesh file")
    if path.suffix.lower() == ".ac":
        return read_ac3d(path)
    import trimesh

    try:
        loaded = trimesh.load_mesh(path, process=False)
    except Exception as e:  # trimesh raises many types for foreign files
        raise InputError(f"{path}: cannot read mesh ({e})") from None
    if len(loaded.faces) == 0:
        raise InputError(f"{path}: mesh has no faces")
    return Mesh(np.asarray(loaded.vertices, float), np.asarray(loaded.faces, np.int64))


def canonical_target(mesh: Mesh, length: float | None = None, ac3d: bool = False) -> Mesh:
    """The mesh in the target frame: (for AC3D files) rotated to x forward, y left, z up,
    centred on its bounding box and, if `length` is given, scaled so its x extent is `length`."""
    v = mesh.vertices @ R_TARGET_AC3D.T if ac3d else mesh.vertices.copy()
    used = np.unique(mesh.faces)
    lo, hi = v[used].min(0), v[used].max(0)
    v = v - 0.5 * (lo + hi)
    if length is not None:
        extent = hi[0] - lo[0]
        if extent <= 0:
            raise InputError("mesh has no extent along its forward axis")
        v = v * (length / extent)
    return Mesh(v, mesh.faces)


def load_target(path: str | Path, length: float | None = None) -> Mesh:
    """Read a target mesh and put it in the canonical target frame (see `canonical_target`)."""
    path = Path(path)
    return canonical_target(read_mesh(path), length, ac3d=path.suffix.lower() == ".ac")


def sample_surface(
    mesh: Mesh, count: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """`count` points uniformly by area on `mesh`: (count, 3) points and the index of the face
    each lies on. The one area-weighted sampler of hfrecon (truth files, prior data, scoring).

    The draws are fixed: faces by `rng.choice` over the non-degenerate faces with p = area /
    total, then all u, then all v, folded onto the triangle. Truth files and prior datasets were
    made with exactly these draws; trimesh's sampler (cumulative-area search, interleaved u, v)
    would give other points from the same seed and change every simulated truth file."""
    faces = np.asarray(mesh.faces, np.int64).reshape(-1, 3)
    tri = np.asarray(mesh.vertices, np.float64)[faces]
    area2 = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    keep = np.flatnonzero(area2 > 0)
    total = float(area2[keep].sum())
    if not np.isfinite(total) or total <= 0:
        raise InputError("mesh has no surface area to sample")
    pick = rng.choice(len(keep), size=count, p=area2[keep] / total)
    u, v = rng.random(count), rng.random(count)
    flip = u + v > 1  # fold the unit square onto the triangle
    u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
    t = tri[keep][pick]
    pts = t[:, 0] + u[:, None] * (t[:, 1] - t[:, 0]) + v[:, None] * (t[:, 2] - t[:, 0])
    return pts, keep[pick]


def face_normals(mesh: Mesh, face_index: np.ndarray) -> np.ndarray:
    """Unit normals (N, 3) of the given faces (right-hand winding; zero-area faces give nan)."""
    tri = np.asarray(mesh.vertices, np.float64)[np.asarray(mesh.faces)[face_index]]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    return cross / np.linalg.norm(cross, axis=1)[:, None]
