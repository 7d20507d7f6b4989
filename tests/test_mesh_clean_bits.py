"""Issue 18, eleventh session: `meshing.clean` in one numba pass (out_kernels.clean_faces) keeps
the faces and vertices the plain formula keeps, in the same order."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from hfrecon.meshing import clean
from hfrecon.types import Mesh


def _plain(mesh: Mesh, min_faces: int) -> Mesh:
    v, f = mesh.vertices, mesh.faces
    f = f[(f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])]
    if min_faces > 0 and len(f):
        e = np.concatenate([f[:, :2], f[:, 1:]])
        g = coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(len(v), len(v)))
        _, label = connected_components(g, directed=False)
        sizes = np.bincount(label[f[:, 0]], minlength=len(v))[label[f[:, 0]]]
        f = f[sizes >= min_faces]
    used = np.zeros(len(v), bool)
    used[f.ravel()] = True
    return Mesh(v[used], (np.cumsum(used) - 1)[f].astype(np.int64))


@pytest.mark.parametrize("min_faces", [0, 1, 3, 8])
def test_clean_is_the_plain_filter_components_and_renumbering(min_faces):
    rng = np.random.default_rng(min_faces)
    n = 300
    faces = rng.integers(0, n, (400, 3))
    faces[::7, 1] = faces[::7, 0]  # repeated vertices
    faces[5::11, 2] = faces[5::11, 1]
    mesh = Mesh(rng.normal(size=(n + 20, 3)), faces)  # 20 vertices no face uses
    got, want = clean(mesh, min_faces, 0, 0), _plain(mesh, min_faces)
    assert got.faces.dtype == np.int64 and np.array_equal(got.faces, want.faces)
    assert np.array_equal(got.vertices, want.vertices)


def test_a_face_beyond_the_vertices_is_an_error():
    mesh = Mesh(np.zeros((3, 3)), np.array([[0, 1, 3]]))
    with pytest.raises(ValueError, match="does not exist"):
        clean(mesh, 0, 0, 0)
