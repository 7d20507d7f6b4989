"""The AC3D reader on a small hand-written file: nested loc/rot, a quad, a line surface that is
dropped, a data block that must be skipped whole; and the AC3D -> target frame rotation."""

from __future__ import annotations

import numpy as np

from hfrecon.meshes import load_target, read_ac3d

AC = """AC3D b
MATERIAL "grey" rgb 0.5 0.5 0.5  amb 0.2 0.2 0.2  emis 0 0 0  spec 0 0 0  shi 10  trans 0
OBJECT world
kids 2
OBJECT poly
name "quad"
data 10
numvert 99
loc 1 0 0
numvert 4
0 0 0
1 0 0
1 1 0
0 1 0
numsurf 2
SURF 0x10
mat 0
refs 4
0 0 0
1 1 0
2 1 1
3 0 1
SURF 0x12
mat 0
refs 2
0 0 0
2 0 0
kids 1
OBJECT poly
name "child"
rot 0 1 0 -1 0 0 0 0 1
loc 0 0 2
numvert 3
0 0 0
1 0 0
0 1 0
numsurf 1
SURF 0x20
mat 0
refs 3
0 0 0
1 0 0
2 0 0
kids 0
OBJECT poly
name "wire"
numvert 2
5 5 5
6 6 6
numsurf 1
SURF 0x1
mat 0
refs 2
0 0 0
1 0 0
kids 0
"""


def test_read_ac3d_hand_written(tmp_path):
    path = tmp_path / "t.ac"
    path.write_text(AC)
    mesh = read_ac3d(path)
    # quad shifted by its loc; the child is relative to the quad: rot (row-major 9 numbers)
    # then its loc, then the parent's loc; the wire object has only a line and is dropped
    expected = [
        [1, 0, 0], [2, 0, 0], [2, 1, 0], [1, 1, 0],
        [1, 0, 2], [1, -1, 2], [2, 0, 2],
    ]  # fmt: skip
    np.testing.assert_allclose(mesh.vertices, expected, atol=1e-12)
    np.testing.assert_array_equal(mesh.faces, [[0, 1, 2], [0, 2, 3], [4, 5, 6]])
    assert mesh.faces.dtype == np.int64


def test_ac3d_axes_to_target_frame(tmp_path):
    # a FlightGear-style model: x aft, y up, z left; the nose at x = -3, the fin on top (y),
    # the port wing tip at z = +2
    ac = """AC3D b
OBJECT poly
numvert 4
-3 0 0
3 0 0
3 1.5 0
0 0 2
numsurf 2
SURF 0x10
refs 3
0 0 0
1 0 0
2 0 0
SURF 0x10
refs 3
0 0 0
1 0 0
3 0 0
kids 0
"""
    path = tmp_path / "plane.ac"
    path.write_text(ac)
    m = load_target(path, length=12.0)
    v = m.vertices
    nose, tail, fin, port = v
    assert np.argmax(v[:, 0]) == 0 and nose[0] == 6.0 and tail[0] == -6.0  # nose +x, 12 m
    assert fin[2] == v[:, 2].max() and fin[2] > 0  # fin up +z
    assert port[1] == v[:, 1].max() and port[1] > 0  # port wing +y
    np.testing.assert_allclose(0.5 * (v.min(0) + v.max(0)), 0.0, atol=1e-12)
    # a proper rotation: handedness is kept
    e = v[[0, 2, 3]] - v[1]
    assert (
        np.linalg.det(e)
        * np.linalg.det(np.array([[-3, 0, 0], [3, 1.5, 0], [0, 0, 2]], float) - [3, 0, 0])
        > 0
    )
