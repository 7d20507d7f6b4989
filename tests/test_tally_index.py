"""Issue 18 (tally-17): the pass tally's look-ups as box slices (`tally_index.axis_boxes`) give
the general look-up's (`counts._lookup`) sums bit for bit, and are not used where they could
differ."""

import numpy as np
import pytest

from hfrecon import counts, tally_index
from hfrecon.counts import PassTally
from hfrecon.types import GridSpec

REGION = GridSpec(np.array([-3.95, -2.85, -0.198378]), 0.1, (40, 57, 16))  # y: -2.9 .. 2.8


def _tally(reflection, seed=0):
    t = PassTally(REGION, 0.3, reflection, cells=1.7)
    rng = np.random.default_rng(seed)
    t._passes[...] = rng.integers(0, 40, REGION.shape) * rng.random(REGION.shape) ** 3
    return t


def _general(t, spec, monkeypatch):
    """The same tally read by the general path only (no boxes)."""
    g = PassTally(t.region, t.stop, t.reflection, t.cells)
    g._passes[...] = t._passes
    with monkeypatch.context() as m:
        m.setattr(counts, "axis_boxes", lambda *a: None)
        return g._region_passes(spec), g.free(spec)


def _flip_y(t_y):
    M = np.diag([1.0, -1.0, 1.0, 1.0])
    M[1, 3] = t_y
    return M


SPECS = [
    REGION,  # the region itself
    GridSpec(REGION.origin - [2.0, 2.0, 0.7], 0.1, (181, 153, 73)),  # around it
    GridSpec(REGION.origin + [0.3, 0.5, -0.2], 0.1, (20, 30, 40)),  # part of it, one side out
    GridSpec(REGION.origin + [0.3, 1.0, 0.2], 0.1, (12, 9, 5)),  # inside it
    GridSpec(REGION.origin + [9.0, 0.0, 0.0], 0.1, (5, 5, 5)),  # beside it: no cells
]
MAPS = [
    None,
    _flip_y(-0.1),  # the region's own flip (y -> -0.1 - y: cell i -> 55 - i)
    _flip_y(0.0),  # a flip onto the lattice shifted by one cell
    _flip_y(1.337),  # a plane off the lattice's symmetry: half the images leave the region
    np.diag([-1.0, 1.0, 1.0, 1.0]),  # across x = 0
]


@pytest.mark.parametrize("spec", SPECS)
@pytest.mark.parametrize("M", MAPS)
def test_boxes_give_the_general_lookups_bits(spec, M, monkeypatch):
    t = _tally(M, seed=len(spec.shape) + spec.shape[0])
    want, want_free = _general(t, spec, monkeypatch)
    got = t._region_passes(spec)
    if want is None:
        assert got is None
        return
    assert got is not None and got[0] == want[0]
    assert got[1].dtype == np.float64 and got[1].tobytes() == want[1].tobytes()
    assert t.free(spec).tobytes() == want_free.tobytes()
    key = next(iter(t._index))
    kinds = [k for k, _ in t._index[key]]
    assert kinds == ["box"] * (1 if M is None else 2)  # these maps are all boxes
    assert float(want[1].sum()) > 0 or spec.shape == (5, 5, 5)


def test_a_changing_tally_and_lattice_keep_the_general_bits(monkeypatch):
    t = _tally(_flip_y(-0.1), seed=5)
    for n, spec in enumerate([SPECS[1], SPECS[1], REGION, SPECS[2], REGION]):
        t._passes[n::3] += 1.5  # the tally grows between output frames
        want, _ = _general(t, spec, monkeypatch)
        got = t._region_passes(spec)
        assert got is not None and want is not None
        assert got[1].tobytes() == want[1].tobytes()


def test_maps_that_are_not_boxes_are_left_to_the_general_lookup(monkeypatch):
    c, s = np.cos(0.3), np.sin(0.3)
    n = np.array([-s, c, 0.0])  # a vertical plane 0.3 rad off the y axis's normal
    rot = np.eye(4)
    rot[:3, :3] -= 2 * np.outer(n, n)
    on_faces = _flip_y(REGION.lower[1] * 2 + 5.65)  # every image on a face between two cells
    scaled = np.diag([1.0, 2.0, 1.0, 1.0])  # two cells per step along y
    for M in (rot, on_faces, scaled):
        assert tally_index.axis_boxes(REGION, REGION, M[:3, :3], M[:3, 3]) is None
        t = _tally(M, seed=2)
        want, want_free = _general(t, SPECS[1], monkeypatch)
        got = t._region_passes(SPECS[1])
        assert got is not None and want is not None
        assert got[1].tobytes() == want[1].tobytes()
        assert t.free(SPECS[1]).tobytes() == want_free.tobytes()
        kinds = [k for k, _ in next(iter(t._index.values()))]
        assert kinds[0] == "box" and not isinstance(kinds[1], str)  # the general entry


def test_a_flip_near_a_face_is_refused_and_one_clear_of_it_is_taken():
    R = np.diag([1.0, -1.0, 1.0])
    near = np.array([0.0, REGION.lower[1] * 2 + 5.65 + 1e-13, 0.0])  # 1e-12 cells off a face
    assert tally_index.axis_boxes(REGION, REGION, R, near) is None
    clear = near + [0.0, 1e-6, 0.0]
    box = tally_index.axis_boxes(REGION, REGION, R, clear)
    assert box is not None and box[1][1] == slice(56, None, -1) and box[0][1] == slice(0, 57)
