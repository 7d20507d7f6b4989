"""The ground-truth file of a simulated dive, `<stem>.truth.npz`: its one reader and one writer.

Contents (world frame, metres): target_vertices (V,3) float64, target_faces (F,3) int64,
seabed_vertices, seabed_faces, surface_points (M,3) float32 (dense area-weighted samples of the
target surface), surface_normals (M,3) float32, seen (M,) bool (a noise-free hit came within
seen_radius), seen_radius, T_world_target (4,4), target_size (3,), T_base_sensor (4,4),
stamps_ns (K,) int64 (one per sonar frame), T_world_base_true / T_world_base_logged (K,4,4) and
meta (a JSON string). Only the target mesh, surface_points and seen are required: the rest is
optional so that hand-made truth files (tests, other simulators) load too."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hfrecon.errors import InputError
from hfrecon.npz import read_npz
from hfrecon.types import Mesh

REQUIRED = ("target_vertices", "target_faces", "surface_points", "seen")
# optional arrays, with the dtype each is stored in; the order is the file's key order
OPTIONAL = (
    ("surface_normals", np.float32),
    ("seen_radius", np.float64),
    ("T_base_sensor", np.float64),
    ("stamps_ns", np.int64),
    ("T_world_base_true", np.float64),
    ("T_world_base_logged", np.float64),
)
COMPRESS_LEVEL = 6  # what np.savez_compressed used, so files keep their size


@dataclass(frozen=True)
class Truth:
    """A dive's ground truth; arrays in the world frame (see the module docstring)."""

    target: Mesh
    seabed: Mesh  # empty where the dive had none
    surface_points: np.ndarray  # (M, 3) float64
    seen: np.ndarray  # (M,) bool
    T_world_target: np.ndarray = field(default_factory=lambda: np.eye(4))
    target_size: np.ndarray = field(default_factory=lambda: np.zeros(3))
    surface_normals: np.ndarray | None = None
    seen_radius: float | None = None
    T_base_sensor: np.ndarray | None = None
    stamps_ns: np.ndarray | None = None
    T_world_base_true: np.ndarray | None = None
    T_world_base_logged: np.ndarray | None = None
    meta: str = "{}"  # JSON text, kept verbatim so a file round-trips unchanged

    @classmethod
    def load(cls, path: Path) -> Truth:
        """Read a truth file; a missing or malformed file is a one-line InputError."""
        path = Path(path)
        data = read_npz(path, "truth")
        missing = [k for k in REQUIRED if k not in data]
        if missing:
            raise InputError(f"{path}: not a truth file (missing {', '.join(missing)})")
        try:
            target = _mesh(data["target_vertices"], data["target_faces"])
            seabed = _mesh(
                data.get("seabed_vertices", np.zeros((0, 3))),
                data.get("seabed_faces", np.zeros((0, 3), np.int64)),
            )
            pts = np.asarray(data["surface_points"], np.float64).reshape(-1, 3)
            seen = np.asarray(data["seen"], bool).reshape(-1)
            T = np.asarray(data.get("T_world_target", np.eye(4)), np.float64).reshape(4, 4)
            size = np.asarray(data.get("target_size", np.zeros(3)), np.float64).reshape(3)
            extra: dict[str, Any] = {k: np.asarray(data[k], dt) for k, dt in OPTIONAL if k in data}
        except (ValueError, TypeError) as e:
            raise InputError(f"{path}: malformed truth file ({e})") from None
        if len(seen) != len(pts) or len(pts) == 0:
            raise InputError(f"{path}: surface_points and seen must be non-empty and match")
        if "seen_radius" in extra:
            extra["seen_radius"] = float(extra["seen_radius"])
        meta = str(data["meta"]) if "meta" in data else "{}"
        return cls(target, seabed, pts, seen, T, size, meta=meta, **extra)

    def arrays(self) -> dict[str, np.ndarray]:
        """The file's arrays in the file's key order and dtypes (what `save` writes)."""
        out = {
            "target_vertices": np.asarray(self.target.vertices, np.float64),
            "target_faces": np.asarray(self.target.faces, np.int64),
            "seabed_vertices": np.asarray(self.seabed.vertices, np.float64).reshape(-1, 3),
            "seabed_faces": np.asarray(self.seabed.faces, np.int64).reshape(-1, 3),
            "surface_points": np.asarray(self.surface_points, np.float32),
        }
        if self.surface_normals is not None:
            out["surface_normals"] = np.asarray(self.surface_normals, np.float32)
        out["seen"] = np.asarray(self.seen, bool)
        if self.seen_radius is not None:
            out["seen_radius"] = np.float64(self.seen_radius)
        out["T_world_target"] = np.asarray(self.T_world_target, np.float64)
        out["target_size"] = np.asarray(self.target_size, np.float64)
        for key, dtype in OPTIONAL[2:]:
            value = getattr(self, key)
            if value is not None:
                out[key] = np.asarray(value, dtype)
        out["meta"] = np.array(self.meta)
        return out

    def save(self, path: Path) -> None:
        """Write the truth file atomically (temp file, fsync, rename)."""
        from hfrecon.atomic import write_npz

        write_npz(Path(path), self.arrays(), compresslevel=COMPRESS_LEVEL)


def _mesh(vertices, faces) -> Mesh:
    v = np.asarray(vertices, np.float64).reshape(-1, 3)
    f = np.asarray(faces).reshape(-1, 3)
    if len(f) and (not np.issubdtype(f.dtype, np.integer) or f.min() < 0 or f.max() >= len(v)):
        raise ValueError("faces must index the vertices")
    return Mesh(v, f.astype(np.int64))


def truth_path_for(log: Path) -> Path:
    """`<log stem>.truth.npz` beside a log (`X.mcap` -> `X.truth.npz`)."""
    log = Path(log)
    return log.with_name(log.name.rsplit(".", 1)[0] + ".truth.npz")
