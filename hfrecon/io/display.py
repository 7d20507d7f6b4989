"""What the viewer sinks share: which cells to show, their colours, vertex normals."""

from __future__ import annotations

import numpy as np

from hfrecon.types import GridSpec, Mesh

# a perceptual blue -> green -> yellow ramp (viridis-like control points), RGB 0..255
_RAMP = np.array(
    [[68, 1, 84], [59, 82, 139], [33, 145, 140], [94, 201, 98], [253, 231, 37]], np.float64
)


def colours(p: np.ndarray) -> np.ndarray:
    """(N,) probabilities in [0, 1] -> (N, 3) uint8 RGB on the ramp."""
    x = np.clip(np.asarray(p, np.float64), 0.0, 1.0) * (len(_RAMP) - 1)
    i = np.minimum(x.astype(int), len(_RAMP) - 2)
    f = (x - i)[:, None]
    return np.rint(_RAMP[i] * (1 - f) + _RAMP[i + 1] * f).astype(np.uint8)


class CellPicker:
    """Cells of a grid above a threshold (centres computed for the picked cells only)."""

    def __init__(self, threshold: float) -> None:
        self.threshold = float(threshold)

    def __call__(self, grid: np.ndarray, spec: GridSpec) -> tuple[np.ndarray, np.ndarray]:
        """(centres (K, 3) float32, probabilities (K,) float32) of cells above the threshold."""
        flat = np.asarray(grid, np.float32).ravel()
        idx = np.flatnonzero(flat > self.threshold)
        ijk = np.unravel_index(idx, spec.shape)
        # the same arithmetic as GridSpec.centres (origin + resolution * index), in C order
        centres = np.column_stack(
            [spec.origin[a] + spec.resolution * ijk[a].astype(np.float64) for a in range(3)]
        )
        return centres.astype(np.float32).reshape(-1, 3), flat[idx]


def vertex_normals(mesh: Mesh) -> np.ndarray:
    """Area-weighted unit vertex normals, (V, 3) float32."""
    v, f = mesh.vertices, mesh.faces
    n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    idx = f.ravel()  # each face's normal goes to its three corners
    out = np.stack(
        [np.bincount(idx, np.repeat(n[:, d], 3), minlength=len(v)) for d in range(3)], axis=1
    )
    norm = np.linalg.norm(out, axis=1, keepdims=True)
    return (out / np.where(norm > 0, norm, 1.0)).astype(np.float32)
