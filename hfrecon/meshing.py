"""Surface extraction: marching cubes on an occupancy grid at an iso level (scikit-image), in
world coordinates; cleaned (degenerate triangles and small components removed, optional open3d
Taubin smoothing and quadric decimation). The one iso-surface of hfrecon: `process` writes it
and `evaluate` scores it. Writing files is the io layer's job (hfrecon.io.ply)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from skimage.measure import marching_cubes as _skimage_marching_cubes

from hfrecon.config import MeshConfig
from hfrecon.errors import ConfigError
from hfrecon.types import GridSpec, Mesh

# values equal to the level count as outside, so a level of 0.5 leaves unknown (0.5) cells free
LEVEL_EPS = 1e-6


def empty_mesh() -> Mesh:
    """A mesh with no vertices and no faces."""
    return Mesh(np.zeros((0, 3), np.float64), np.zeros((0, 3), np.int64))


@dataclass(frozen=True, kw_only=True)
class Mesher:
    """Marching cubes at `level` plus open3d cleaning; `from_config(cfg.meshing)` builds it
    (the defaults live in hfrecon.config.MeshConfig only)."""

    level: float
    min_component_faces: int
    smooth_iterations: int
    decimate_faces: int
    ridge: bool
    ridge_sigma: float
    ridge_space: str = "p"

    @classmethod
    def from_config(cls, cfg: MeshConfig) -> Mesher:
        """Unpack a MeshConfig."""
        return cls(
            level=cfg.level,
            min_component_faces=cfg.min_component_faces,
            smooth_iterations=cfg.smooth_iterations,
            decimate_faces=cfg.decimate_faces,
            ridge=cfg.ridge,
            ridge_sigma=cfg.ridge_sigma,
            ridge_space=cfg.ridge_space,
        )

    def surface_grid(self, grid: np.ndarray, region: np.ndarray | None = None) -> np.ndarray:
        """The fused grid the surface is extracted from: `ridge_thin` at `level` (within `region`
        when given) when `ridge`, else `grid` itself. `process` writes and meshes this grid, so
        `evaluate` scores it."""
        if not self.ridge:
            return grid
        return ridge_thin(grid, self.level, self.ridge_sigma, region, space=self.ridge_space)

    def __call__(self, grid: np.ndarray, spec: GridSpec, mask: np.ndarray | None = None) -> Mesh:
        """Extract and clean the `level` iso-surface of `grid` (nx, ny, nz) laid out by `spec`
        (only between cells of `mask` when given)."""
        mesh = marching_cubes(grid, spec, self.level, mask)
        if len(mesh.faces) == 0:
            return mesh
        return clean(mesh, self.min_component_faces, self.smooth_iterations, self.decimate_faces)

    def target(self, grid: np.ndarray, spec: GridSpec, mask: np.ndarray) -> Mesh:
        """The target's mesh: the surface between cells of the target `mask` (so every vertex
        lies in the target box + margin), cleaned (components under `min_component_faces`
        dropped). No rule relative to the largest component: on the sample logs the small
        components are true target parts (struts, wing tips) and the big ones seabed patches."""
        return self(grid, spec, mask)


def marching_cubes(
    grid: np.ndarray, spec: GridSpec, level: float, mask: np.ndarray | None = None
) -> Mesh:
    """Raw iso-surface of `grid` just above `level`, vertices in world metres, triangles wound so
    normals face free space; empty when not crossed. The grid is padded with one layer of free
    cells so surfaces reaching its border close. With `mask`, only cubes whose eight corners are
    mask cells are meshed, so every vertex lies between two mask cell centres."""
    grid = np.asarray(grid, dtype=np.float32)
    iso = float(level) + LEVEL_EPS
    above = grid > iso
    inside = above if mask is None else above[mask]
    if min(grid.shape) < 2 or not inside.any() or inside.all():
        return empty_mesh()
    keep = _high_cut(above)  # the cubes past it have no corner above iso: no vertex there
    vol = np.pad(grid[keep], 1, constant_values=0.0)
    cubes = None
    if mask is not None:
        m = np.pad(np.asarray(mask, bool)[keep], 1, constant_values=False)
        # skimage meshes, for a True cell (x, y, z), the cube whose highest corner it is
        cubes = np.zeros_like(m)
        cubes[1:, 1:, 1:] = m[1:, 1:, 1:]
        for dx, dy, dz in np.ndindex(2, 2, 2):
            cubes[1:, 1:, 1:] &= m[1 - dx : m.shape[0] - dx, 1 - dy : m.shape[1] - dy,
                                   1 - dz : m.shape[2] - dz]  # fmt: skip
        if not cubes.any():
            return empty_mesh()
    try:
        verts, faces, _, _ = _skimage_marching_cubes(
            vol, level=iso, spacing=(spec.resolution,) * 3, mask=cubes
        )
    except (ValueError, RuntimeError):  # no crossing inside the mask
        return empty_mesh()
    if len(faces) == 0:
        return empty_mesh()
    verts = verts.astype(np.float64) - spec.resolution + np.asarray(spec.origin, np.float64)
    # scikit-image winds triangles towards rising values; flip so normals face free space
    return Mesh(verts, np.ascontiguousarray(faces[:, ::-1], dtype=np.int64))


def _high_cut(above: np.ndarray) -> tuple[slice, slice, slice]:
    """Issue 18: the grid up to one cell past the last cell `above` the level on each axis's
    high side. Marching cubes of the cut grid (padded) visits the same cubes at the same
    indices up to there, and the cubes it no longer visits have no corner above the level, so
    it makes the same vertices (the same bits) and triangles in the same order, in less time.
    The low side is not cut: shifted indices would round the vertices differently."""
    stop = []
    for a in range(3):
        along = np.flatnonzero(above.any(axis=tuple(b for b in range(3) if b != a)))
        stop.append(min(int(along[-1]) + 2, above.shape[a]))
    return slice(0, stop[0]), slice(0, stop[1]), slice(0, stop[2])


def ridge_thin(
    grid: np.ndarray,
    level: float,
    sigma: float,
    region: np.ndarray | None = None,
    field: np.ndarray | None = None,
    *,
    space: str = "p",
) -> np.ndarray:
    """Issue 16: the surface on the ridge of P instead of an iso-level of a fat shell.

    A cell above 0.5 keeps its P only where it is the maximum of P (smoothed by a Gaussian of
    `sigma` cells) one cell either way along its direction of strongest negative curvature (the
    Hessian's eigenvector of the most negative eigenvalue, which must be < 0). Every other cell
    above 0.5 is squeezed linearly into (0.5, level], so the iso-surface at `level` wraps the
    one-cell sheet along the ridge, while the cells' order (the ROC-AUC) changes little. Cells at
    or below 0.5 are unchanged. With `region` (bool, like `grid`) only its cells are thinned (the
    target box: what is meshed as the target and scored), the rest is returned as it is.
    `field` (like `grid`; None: `ridge_field(grid, space)`, P itself for "p") is the field
    whose ridge is tested instead of P (`ridge_field`: P's log-odds where
    `meshing.ridge_space` is "logit"). The work is done on the bounding box of the cells to
    thin, padded by the reach of the smoothing, the two differences and the interpolation, so
    each thinned cell gets the very values the whole grid would give it (tested); the second
    differences only at the cells to thin (`_diff`: np.gradient's, at points). Cost: one
    Hessian at the cells above 0.5."""
    from scipy.ndimage import gaussian_filter

    if not 0.5 < level < 1.0:
        raise ConfigError(f"meshing.ridge needs meshing.level in (0.5, 1), got {level}")
    ridge_field(np.zeros(0), space)  # a bad space is an error whatever the grid
    full = np.asarray(grid, np.float32)
    above = full > 0.5 if region is None else (full > 0.5) & np.asarray(region, bool)
    cand = np.argwhere(above)
    if len(cand) == 0:
        return full.copy()
    pad = int(4.0 * sigma + 0.5) + 3  # gaussian_filter's radius (truncate 4) + 2 + 1 cells
    lo = np.maximum(cand.min(axis=0) - pad, 0)
    hi = np.minimum(cand.max(axis=0) + pad + 1, full.shape)
    box = tuple(slice(a, b) for a, b in zip(lo, hi, strict=True))
    if field is None:  # the field on the box only: per cell, the same values
        p = ridge_field(np.asarray(grid)[box], space)
        p = full[box] if p is None else p
    else:
        p = np.asarray(field)[box]
    cand = cand - lo
    s = gaussian_filter(p.astype(np.float64), sigma) if sigma > 0 else p.astype(np.float64)
    if min(s.shape) < 2:  # np.gradient's own error
        np.gradient(s)
    from hfrecon import ridge_kernels as rk

    hs = rk.hessians(s, cand)  # np.gradient(np.gradient(s)[i])[j] at `cand`, symmetrised
    decided = rk.decide(s, cand, hs)  # eigh's answer where a bound proves it (ridge_kernels)
    off = decided == rk.OFF
    unsure = np.flatnonzero(decided == rk.UNSURE)
    if len(unsure):
        off[unsure] = _off_ridge(s, cand[unsure], hs[unsure])
    out = full.copy()
    idx = tuple((cand[off] + lo).T)
    out[idx] = 0.5 + (level - 0.5) * (out[idx] - 0.5) / 0.5
    return out


def _off_ridge(s: np.ndarray, cand: np.ndarray, hs: np.ndarray) -> np.ndarray:
    """Not on the ridge (numpy's eigh): the smallest eigenvalue of `hs` is not < 0, or `s` one
    cell along its eigenvector, either way, is above `s` at the cell."""
    val, vec = np.linalg.eigh(hs)
    n = vec[:, :, 0]  # eigh sorts ascending: the most negative curvature comes first
    here = s[tuple(cand.T)]
    ahead, behind = _trilinear(s, (cand + n).T), _trilinear(s, (cand - n).T)
    return ~((val[:, 0] < 0) & (here >= ahead) & (here >= behind))


def _diff(f: np.ndarray, at: np.ndarray, axis: int) -> np.ndarray:
    """np.gradient(f, axis=axis)[tuple(at.T)] (unit spacing, edge order 1) at the integer
    points `at` (M, 3) alone, by the same operations: (f[i + 1] - f[i - 1]) / 2 inside, the
    one-sided difference (divided by 1) at the first and last cell; f.shape[axis] >= 2."""
    n = f.shape[axis]
    i = at[:, axis]
    ahead, behind = at.copy(), at.copy()
    ahead[:, axis] = np.where(i < n - 1, i + 1, i)
    behind[:, axis] = np.where(i > 0, i - 1, i)
    step = np.where((i > 0) & (i < n - 1), 2.0, 1.0)
    return (f[tuple(ahead.T)] - f[tuple(behind.T)]) / step


LOGIT_EPS = 1e-3  # the fusion rules' clip: log-odds within +-6.9


def _trilinear(values: np.ndarray, coords: np.ndarray) -> np.ndarray:
    """map_coordinates(values, coords, order=1, mode="nearest"), the same bits (numba inside the
    grid, scipy otherwise)."""
    from hfrecon import out_kernels

    c = np.ascontiguousarray(coords, np.float64)
    if values.dtype == np.float64 and out_kernels.inside_lattice(values.shape, list(c)):
        return out_kernels.trilinear_points(values, c)
    from scipy.ndimage import map_coordinates

    return map_coordinates(values, coords, order=1, mode="nearest")


def ridge_field(grid: np.ndarray, space: str) -> np.ndarray | None:
    """The field `ridge_thin` tests for `meshing.ridge_space`: None for "p" (P itself), P's
    log-odds (P clipped to [1e-3, 1 - 1e-3]) for "logit". Issue 16, fourth pass: P saturates
    where the count expert has many hits (3 and 6 hits: P_c 0.86 and 0.98), so the ridge of a
    thick noisy shell of P is flat and the test keeps noise bumps; its log-odds keep the peak."""
    if space == "p":
        return None
    if space != "logit":
        raise ConfigError(f"meshing.ridge_space must be 'p' or 'logit', got {space!r}")
    q = np.clip(np.asarray(grid, np.float64), LOGIT_EPS, 1.0 - LOGIT_EPS)
    return np.log(q / (1.0 - q))


def vertex_normals(mesh: Mesh) -> np.ndarray:
    """Unit area-weighted vertex normals (V, 3), facing where the faces' winding points."""
    tri = mesh.vertices[mesh.faces]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])  # length = 2 x area
    # per vertex the sum in np.add.at's order (corner 0 of every face, then 1, then 2):
    # bincount adds in index order from 0 too, so the same bits
    idx = np.asarray(mesh.faces, np.int64).T.reshape(-1)
    n = np.zeros((len(mesh.vertices), 3), np.float64)
    for d in range(3):
        n[:, d] = np.bincount(idx, np.tile(cross[:, d], 3), minlength=len(mesh.vertices))
    norm = np.linalg.norm(n, axis=1, keepdims=True)
    return np.divide(n, norm, out=np.zeros_like(n), where=norm > 0)


def crop_faces(mesh: Mesh, keep: np.ndarray) -> Mesh:
    """The faces where `keep` (F,) is True, unreferenced vertices dropped."""
    return _compact(mesh.vertices, mesh.faces[np.asarray(keep, bool)])


def clean(mesh: Mesh, min_component_faces: int, smooth_iterations: int, decimate: int) -> Mesh:
    """Drop triangles with a repeated vertex and components of fewer than `min_component_faces`
    faces (scipy connected components: open3d's clustering is ~10x slower on survey-sized
    meshes), then optionally Taubin-smooth and quadric-decimate with open3d."""
    from hfrecon.out_kernels import clean_faces

    v = mesh.vertices
    f = np.ascontiguousarray(mesh.faces, np.int64).reshape(-1, 3)
    if len(f) and (f.min() < 0 or f.max() >= len(v)):
        raise ValueError("a face refers to a vertex that does not exist")
    # zero-area triangles stay: marching cubes' slivers keep the surface closed; one numba
    # pass (out_kernels.clean_faces) for the filter, the components and `_compact`'s numbering
    used, f = clean_faces(len(v), f, int(min_component_faces))
    mesh = Mesh(v[used], f)
    if (smooth_iterations > 0 or decimate > 0) and len(mesh.faces):
        mesh = _open3d_smooth_decimate(mesh, smooth_iterations, decimate)
    return mesh


def _component_sizes(n_vertices: int, faces: np.ndarray) -> np.ndarray:
    """For each face, the number of faces in its edge-connected component (the components of
    the graph of the edges (0, 1) and (1, 2) of every face: a union-find in numba; scipy's
    connected components give the same sizes, ~10x slower with the sparse graph's set-up)."""
    f = np.ascontiguousarray(faces, np.int64).reshape(-1, 3)
    if len(f) and (f.min() < 0 or f.max() >= n_vertices):
        raise ValueError("a face refers to a vertex that does not exist")
    from hfrecon.out_kernels import component_sizes

    return component_sizes(int(n_vertices), f)


def _compact(vertices: np.ndarray, faces: np.ndarray) -> Mesh:
    """Drop unreferenced vertices and renumber the faces."""
    used = np.zeros(len(vertices), bool)
    used[faces.ravel()] = True
    new_index = np.cumsum(used) - 1
    return Mesh(vertices[used], new_index[faces].astype(np.int64))


def _open3d_smooth_decimate(mesh: Mesh, smooth_iterations: int, decimate: int) -> Mesh:
    import open3d as o3d  # here only: a process that never smooths or decimates skips its import

    m = o3d.geometry.TriangleMesh(
        o3d.utility.Vector3dVector(np.ascontiguousarray(mesh.vertices, np.float64)),
        o3d.utility.Vector3iVector(np.ascontiguousarray(mesh.faces, np.int32)),
    )
    if smooth_iterations > 0:
        m = m.filter_smooth_taubin(number_of_iterations=smooth_iterations)
    if decimate > 0 and len(m.triangles) > decimate:
        m = m.simplify_quadric_decimation(target_number_of_triangles=decimate)
        m.remove_unreferenced_vertices()
    return Mesh(np.asarray(m.vertices, np.float64), np.asarray(m.triangles, np.int64))
