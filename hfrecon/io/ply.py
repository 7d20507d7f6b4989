"""Binary PLY files of meshes (what `process` writes as `<stem>.fused.ply` / `.scene.ply`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hfrecon.atomic import write_bytes
from hfrecon.types import Mesh


def ply_bytes(mesh: Mesh, normals: np.ndarray | None = None, comment: str = "hfrecon") -> bytes:
    """Binary little-endian PLY of `mesh` (float32 vertices, optional float32 vertex normals,
    int32 indices)."""
    props = ["x", "y", "z"] + (["nx", "ny", "nz"] if normals is not None else [])
    header = (
        f"ply\nformat binary_little_endian 1.0\ncomment {comment}\n"
        f"element vertex {len(mesh.vertices)}\n"
        + "".join(f"property float {p}\n" for p in props)
        + f"element face {len(mesh.faces)}\n"
        "property list uchar int vertex_indices\nend_header\n"
    ).encode("ascii")
    columns = [np.asarray(mesh.vertices, np.float64).reshape(-1, 3)]
    if normals is not None:
        columns.append(np.asarray(normals, np.float64).reshape(-1, 3))
    verts = np.ascontiguousarray(np.hstack(columns), dtype="<f4").tobytes()
    faces = np.zeros(len(mesh.faces), dtype=[("n", "u1"), ("idx", "<i4", (3,))])
    faces["n"] = 3
    faces["idx"] = mesh.faces
    return header + verts + faces.tobytes()


def write_ply(path: Path, mesh: Mesh, normals: np.ndarray | None = None, **kw) -> None:
    """Write `mesh` as binary PLY atomically (an empty mesh gives a valid, empty PLY)."""
    write_bytes(Path(path), ply_bytes(mesh, normals, **kw))
