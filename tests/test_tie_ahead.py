"""The final tie order's distance transforms made ahead (issue 18, the tail after the final P_g,
seventeenth session): with `output.threads` they start beside the final surface grid
(`tie_ahead.start`), and `tie_ahead.order_ties` gives `fusion.order_ties`' bits."""

from __future__ import annotations

import threading

import numpy as np
import pytest
from pipeline_fakes import FakeHilbert, FakePrior, assert_same_result, side_pass
from test_pipeline_overlap import SMALL

from hfrecon import distance, fusion, meshing, tie_ahead, tie_order
from hfrecon.config import load_config
from hfrecon.pipeline import ReconPipeline

WAIT_S = 30.0  # how long the final surface grid waits for the tie order's transforms to start
REAL = meshing.Mesher.surface_grid, distance.distance_to_zero


def _pipe(threads: bool) -> ReconPipeline:
    cfg = load_config(overrides=[*SMALL, f"output.threads={str(threads).lower()}"])
    return ReconPipeline.from_config(cfg, hilbert=FakeHilbert(), prior=FakePrior())


def _grids(seed: int, shape=(24, 20, 18)):
    """A fused grid with cells above and below 0.5, a count grid with a few hits, a box mask."""
    rng = np.random.default_rng(seed)
    fused = rng.uniform(0.3, 0.55, shape).astype(np.float32)
    counts = np.where(rng.random(shape) < 0.02, rng.uniform(0.5, 1.0, shape), 0.0)
    mask = np.zeros(shape, bool)
    mask[3:-4, 2:-3, 4:-2] = True
    return fused, {"fused": fused, "counts": counts.astype(np.float32)}, mask


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_parts_give_the_tie_orders_bits(seed):
    rule = _pipe(False).rule
    fused, grids, mask = _grids(seed)
    want = fusion.order_ties(rule, fused, grids, mask)
    assert not np.array_equal(want, fused)  # the order changed cells here
    parts = tie_ahead.tie_parts(rule, grids, mask)
    got = tie_order.apply(fused, parts)
    assert got.dtype == want.dtype
    np.testing.assert_array_equal(got, want)
    made = tie_order.distances(parts)  # made ahead: the same bits
    np.testing.assert_array_equal(tie_order.apply(fused, parts, lambda: made), want)


def test_no_hit_or_no_mask_leaves_the_grid_itself():
    rule = _pipe(False).rule
    fused, grids, mask = _grids(3)
    none = grids | {"counts": np.zeros_like(grids["counts"])}
    assert tie_order.apply(fused, tie_ahead.tie_parts(rule, none, mask)) is fused
    assert fusion.order_ties(rule, fused, none, mask) is fused
    empty = np.zeros_like(mask)
    assert tie_order.apply(fused, tie_ahead.tie_parts(rule, grids, empty)) is fused
    no_counts = {"fused": fused}
    assert tie_order.apply(fused, tie_ahead.tie_parts(rule, no_counts, mask)) is fused


def test_parts_of_another_count_grid_or_mask_are_not_used():
    pipe = _pipe(True)
    fused, grids, mask = _grids(4)
    ahead = tie_ahead.start(pipe, grids, mask)
    assert ahead is not None and ahead.fits(pipe.rule, grids, mask)
    other = grids | {"counts": grids["counts"].copy()}
    assert not ahead.fits(pipe.rule, other, mask)
    assert not ahead.fits(pipe.rule, grids, ~mask)
    want = fusion.order_ties(pipe.rule, fused, other, ~mask)
    np.testing.assert_array_equal(tie_ahead.order_ties(pipe.rule, fused, other, ~mask, ahead), want)
    assert tie_ahead.start(_pipe(False), grids, mask) is None  # no threads: nothing ahead


def _final(monkeypatch, threads: bool, hold: bool):
    """(the events in order, the final result); with `hold`, the final surface grid waits
    (WAIT_S at most) for a distance transform to start."""
    pipe = _pipe(threads)
    for f in side_pass(8):
        pipe.step(f)
    ending, started, events = threading.Event(), threading.Event(), []
    real_surface, real_distance = REAL

    def surface(self, *a, **k):
        if ending.is_set() and hold:
            started.wait(WAIT_S)
        out = real_surface(self, *a, **k)
        if ending.is_set():
            events.append("surface grid")
        return out

    def to_zero(*a, **k):
        if ending.is_set():
            events.append("distance")
            started.set()
        return real_distance(*a, **k)

    monkeypatch.setattr(meshing.Mesher, "surface_grid", surface)
    monkeypatch.setattr(distance, "distance_to_zero", to_zero)
    ending.set()
    return events, pipe.finish()


def test_the_tie_orders_transforms_start_beside_the_final_surface_grid(monkeypatch):
    events0, inline = _final(monkeypatch, threads=False, hold=False)
    assert events0 == ["surface grid", "distance", "distance"]  # inline: in the order
    events, ahead = _final(monkeypatch, threads=True, hold=True)
    assert events[0] == "distance" and events.count("distance") == 2  # before the surface
    assert "surface grid" in events
    assert_same_result(inline, ahead)
