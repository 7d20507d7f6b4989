"""Partial views of a shape: which surface points a sensor sees from a set of viewpoints.

A sonar pass sees the target from a line of viewpoints, so a view here is the union of what
is visible from several viewpoints along a straight track. Visibility is exact ray casting
against the mesh when one is at hand (open3d RaycastingScene), else hidden-point removal
(Katz et al. 2007, open3d `hidden_point_removal`) on the points alone. All coordinates are in
the unit-length target frame (x forward, y left, z up, length 1).
"""

from __future__ import annotations

import numpy as np

from hfrecon.types import Mesh

# The evaluation "half view": a side pass to port (+y), a little above the target, along more
# than its whole length; the geometry of `hfrecon simulate --trajectory side-pass` in target
# lengths (15 m target, 9 m standoff, 4 m altitude over a seabed the target rests on).
SIDE_PASS = {"side": 1.0, "offset": 0.6, "height": 0.15, "half_length": 1.0, "n": 9}


def pass_viewpoints(
    heading: float, offset: float, height: float, half_length: float, n: int, side: float = 1.0
) -> np.ndarray:
    """(n, 3) viewpoints on a straight track at `heading` (rad, from +x), `offset` to the
    `side` (+1 = left of the track direction) of the origin, `height` above it."""
    d = np.array([np.cos(heading), np.sin(heading), 0.0])
    left = np.array([-d[1], d[0], 0.0])
    s = np.linspace(-half_length, half_length, n)
    return s[:, None] * d + side * offset * left + np.array([0.0, 0.0, height])


def side_pass_viewpoints(**overrides) -> np.ndarray:
    """The evaluation side pass: a track parallel to x, to port and above (see SIDE_PASS)."""
    spec = {**SIDE_PASS, **overrides}
    return pass_viewpoints(
        0.0, spec["offset"], spec["height"], spec["half_length"], spec["n"], spec["side"]
    )


class RayVisibility:
    """Exact visibility of surface points against a mesh, by ray casting."""

    def __init__(self, mesh: Mesh):
        import open3d as o3d

        self.scene = o3d.t.geometry.RaycastingScene()
        self.scene.add_triangles(
            o3d.core.Tensor(mesh.vertices.astype(np.float32)),
            o3d.core.Tensor(mesh.faces.astype(np.uint32)),
        )

    def visible(self, points: np.ndarray, viewpoints: np.ndarray, tol: float = 1e-3) -> np.ndarray:
        """(N,) bool: seen from at least one of the viewpoints (K, 3); a point is hidden from a
        viewpoint when the ray to it hits the mesh more than `tol` (a distance) before it."""
        import open3d as o3d

        seen = np.zeros(len(points), bool)
        for v in np.atleast_2d(viewpoints):
            rays = np.concatenate([np.broadcast_to(v, points.shape), points - v], 1)
            hit = self.scene.cast_rays(o3d.core.Tensor(rays.astype(np.float32)))
            rng = np.linalg.norm(points - v, axis=1)
            seen |= (1.0 - hit["t_hit"].numpy()) * rng <= tol
        return seen


def visible_hpr(points: np.ndarray, viewpoints: np.ndarray, radius_scale: float = 100.0):
    """(N,) bool: seen from at least one viewpoint (K, 3) by hidden-point removal; the
    spherical-flip radius is `radius_scale` times the farthest point's range."""
    import open3d as o3d

    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, float)))
    seen = np.zeros(len(points), bool)
    for v in np.atleast_2d(viewpoints):
        radius = radius_scale * float(np.linalg.norm(points - v, axis=1).max())
        _, idx = pcd.hidden_point_removal(np.asarray(v, float), radius)
        seen[np.asarray(idx, int)] = True
    return seen


def visible(points: np.ndarray, viewpoints: np.ndarray, mesh: Mesh | None = None) -> np.ndarray:
    """(N,) bool visibility from the viewpoints: ray casting with a mesh, else HPR."""
    if mesh is not None:
        return RayVisibility(mesh).visible(points, viewpoints)
    return visible_hpr(points, viewpoints)


def random_pass(rng: np.random.Generator) -> np.ndarray:
    """Viewpoints (K, 3) of one random sonar-like view: a straight pass at any heading, to one
    side and above (most draws), or one point viewpoint from the upper hemisphere."""
    if rng.random() < 0.2:
        az, el = rng.uniform(0, 2 * np.pi), rng.uniform(0.1, 1.4)
        r = rng.uniform(1.0, 2.0)
        return r * np.array([[np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)]])
    return pass_viewpoints(
        heading=rng.uniform(0, 2 * np.pi),
        offset=rng.uniform(0.6, 1.5),
        height=rng.uniform(0.15, 1.2),
        half_length=rng.uniform(0.2, 0.8),
        n=5,
    )


def random_pass_views(
    mesh: Mesh, points: np.ndarray, n_views: int, rng: np.random.Generator, min_share=0.05
) -> np.ndarray:
    """(n_views, N) bool masks of random passes (view 0 is the evaluation side pass); a draw
    that sees under `min_share` of the points is redrawn (up to 10 times)."""
    ray = RayVisibility(mesh)
    masks = [ray.visible(points, side_pass_viewpoints())]
    while len(masks) < n_views:
        for _ in range(10):
            m = ray.visible(points, random_pass(rng))
            if m.mean() >= min_share:
                break
        masks.append(m)
    return np.stack(masks[:n_views])


def mirror_y(points: np.ndarray) -> np.ndarray:
    """(N, 3) reflected across the target's plane of symmetry y = 0 (target frame)."""
    return points * np.array([1.0, -1.0, 1.0], dtype=points.dtype)
