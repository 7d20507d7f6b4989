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
        centres, p, _ = self.pick(grid, spec)
        return centres, p

    def pick(self, grid: np.ndarray, spec: GridSpec) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """As calling it, plus the picked cells' flat indices (K,) in C order."""
        flat = np.asarray(grid, np.float32).ravel()
        idx = np.flatnonzero(flat > self.threshold)
        ijk = np.unravel_index(idx, spec.shape)
        # the same arithmetic as GridSpec.centres (origin + resolution * index), in C order
        centres = np.empty((len(idx), 3), np.float32)
        for a in range(3):
            centres[:, a] = spec.origin[a] + spec.resolution * ijk[a].astype(np.float64)
        return centres, flat[idx], idx


def surface_cells(shape: tuple[int, ...], idx: np.ndarray) -> np.ndarray:
    """(K,) True where a picked cell (flat C-order `idx` of a grid of `shape`, sorted) has a
    face neighbour that is not picked (a cell outside the grid counts as not picked): the
    complement of `ndimage.binary_erosion(picked, border_value=0)` at the picked cells."""
    if not len(idx):
        return np.zeros(0, bool)
    n = tuple(int(s) for s in shape)
    padded = np.zeros(tuple(s + 2 for s in n), bool)  # one free layer around the grid
    ijk = np.unravel_index(idx, n)
    at = np.ravel_multi_index(tuple(i + 1 for i in ijk), padded.shape)
    flat = padded.reshape(-1)
    flat[at] = True
    stride = (padded.shape[1] * padded.shape[2], padded.shape[2], 1)
    inner = np.ones(len(idx), bool)
    for s in stride:
        inner &= flat[at - s]
        inner &= flat[at + s]
    return ~inner


def vertex_normals(mesh: Mesh) -> np.ndarray:
    """Area-weighted unit vertex normals, (V, 3) float32."""
    v = np.asarray(mesh.vertices, np.float64)
    f = np.asarray(mesh.faces)
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    u, w = b - a, c - a
    # np.cross's own arithmetic, component by component (the same bits)
    n = np.empty_like(u)
    n[:, 0] = u[:, 1] * w[:, 2] - u[:, 2] * w[:, 1]
    n[:, 1] = u[:, 2] * w[:, 0] - u[:, 0] * w[:, 2]
    n[:, 2] = u[:, 0] * w[:, 1] - u[:, 1] * w[:, 0]
    idx = f.ravel()  # each face's normal goes to its three corners, in this order
    out = np.empty((len(v), 3), np.float64)
    for d in range(3):
        out[:, d] = np.bincount(idx, np.repeat(n[:, d], 3), minlength=len(v))
    norm = np.linalg.norm(out, axis=1, keepdims=True)
    return (out / np.where(norm > 0, norm, 1.0)).astype(np.float32)
