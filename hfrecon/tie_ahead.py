"""The final tie order's parts that do not read the fused grid, made ahead (issue 18, the tail).

`fusion.order_ties` (`fusion.tie_break`) reads the final fused grid, the count grid and the target
mask. Most of its time goes to two distance transforms (to the nearest cell with a hit, to the
nearest cell outside the target box) over the mask's box, and neither reads the fused grid: they
are fixed once the final result's grids are taken. With `output.threads`, `start` computes them
(and the box, the hits) on a thread of its own while the final grid is lifted and made a surface
(`Mesher.surface_grid`: one thread, the other core idle), and `order_ties` does the rest with
them (`tie_order.apply`: the steps on the fused grid before the transforms are read run while
they may still be made). `fusion.tie_break` is `tie_order.apply` of `tie_order.parts_of` with the
transforms made in line, so both paths are one implementation and give the same bits
(tests/test_tie_ahead.py). Anything
else (no parts, another count grid, rule or mask) goes to `fusion.order_ties` itself."""

from __future__ import annotations

import threading
from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import dataclass

import numpy as np

from hfrecon import expert_calibration, fusion
from hfrecon.tie_order import TieParts, apply, distances, parts_of


def tie_parts(rule, grids: dict, mask: np.ndarray) -> TieParts:
    """`fusion.order_ties`' first steps and `parts_of`, which read no fused grid."""
    rule = expert_calibration.inner(rule)
    if not (isinstance(rule, fusion.SpatialRule) and rule.tie > 0 and "counts" in grids):
        return TieParts(None)
    return parts_of(grids["counts"], mask, rule.tie)


@dataclass(frozen=True)
class Ahead:
    """`tie_parts` and `distances` of (`rule`, `grids["counts"]`, `mask`) being made: `parts`
    and `dist` wait for them."""

    rule: object
    counts: object
    mask: np.ndarray
    parts: Callable[[], TieParts]
    dist: Callable[[], tuple]

    def fits(self, rule, grids: dict, mask: np.ndarray) -> bool:
        """Made from this very rule and count grid (the same objects) and an equal mask."""
        same = self.rule is rule and self.counts is grids.get("counts")
        return same and np.array_equal(self.mask, np.asarray(mask, bool))


def start(pipe, grids: dict, mask: np.ndarray) -> Ahead | None:
    """With `pipe.threads`, `tie_parts` then `distances` of the final grids started now on a
    thread of its own (`hfrecon-tie-ahead`); None without threads (the order then runs
    `fusion.order_ties`)."""
    if not pipe.threads:
        return None
    parts, dist = Future(), Future()
    mask, grids = np.asarray(mask, bool), dict(grids)  # the caller goes on writing its dict

    def run() -> None:
        try:
            head = tie_parts(pipe.rule, grids, mask)
            parts.set_result(head)
            dist.set_result(distances(head) if head.box is not None else None)
        except BaseException as e:  # noqa: BLE001 - raised where `order_ties` waits for it
            for f in (parts, dist):
                if not f.done():
                    f.set_exception(e)

    threading.Thread(target=run, name="hfrecon-tie-ahead", daemon=True).start()
    return Ahead(pipe.rule, grids.get("counts"), mask, parts.result, dist.result)


def order_ties(rule, grid: np.ndarray, grids: dict, mask: np.ndarray, ahead: Ahead | None):
    """`fusion.order_ties(rule, grid, grids, mask)`: with `ahead`'s parts when they fit (the
    steps on `grid` run before its distance transforms are waited for)."""
    if ahead is None or not ahead.fits(rule, grids, mask):
        return fusion.order_ties(rule, grid, grids, mask)
    return apply(grid, ahead.parts(), ahead.dist)
