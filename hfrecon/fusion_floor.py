"""The count floor on the hits' thin sheet (`fusion.count_floor_sheet`, issue 17, floor-22).

Where the gate leaves the prior out (weight 0) the count floor `count_floor_unexplained` (0.35)
makes a cell without a (mirrored) hit cost logit 0.35 = -0.62: the counts trim the noisy shell
the Hilbert map and the mirror put around a ship's or a box's hull. A cell without a hit is
evidence of free space only where hits would have been expected in it. Where the hits around a
cell lie on a thin sheet (their spread across the local plane below a cell: `fusion_mirror`'s
`hit_sheet`, on every side) and the cell lies on that sheet beside a hit, the missing hit is a
sampling gap of a sparsely hit face (a rolled box's faces, a barge's deck), not free space: the
counts there should only add (floor 0.5, logit 0). Beside a thick band of hits (a noisy hull)
a cell without a hit is as likely the halo as the surface, and keeps the floor. The floor still
falls with the passes (the rays that crossed the cell without a return: `PassTally.free`'s e),
as every count floor does: floor = free_floor + (sheet floor - free_floor) e.

Mechanism (no kernel change, the same step before the numba kernel and numpy's path): the count
expert's P_c is raised to that floor in the sheet cells, so `max(P_c, floor(e))` reads it. Those
cells then count as hit cells for the never-seen side's mirror weight, so their mirror log-odds
are first scaled by (the hit-less weight / the hit cells' weight): the mirror is weighted there
as without the floor (the sheet's cells that `fusion.mirror_nohit_sheet` already scaled come
back to their own values up to float32 rounding)."""

from __future__ import annotations

import numpy as np

from hfrecon.fusion_mirror import hit_sheet, sharpened, unseen_cells, unseen_unpassed

FLOOR_OFFSET = 0.5  # a hole in the sheet: its centre within half a cell of the hits' local plane


def sheet_cells(grids: dict[str, np.ndarray], mask: np.ndarray) -> np.ndarray:
    """Bool grid: the cells inside `mask` without a (mirrored) hit on the hits' thin sheet, on
    both sides (`hit_sheet` with `unseen_only=False`, its window and thickness): a 26-neighbour
    of a hit cell whose centre lies within `FLOOR_OFFSET` of the hits' local plane (the mirror
    sheet's 1 cell takes in the cells beside the sheet as well: ship15-port-near-noisy F -0.005
    more)."""
    return hit_sheet(grids, mask, unseen_only=False, offset=FLOOR_OFFSET)


def sheet_floored(grids: dict[str, np.ndarray], mask: np.ndarray, free: np.ndarray | None, *,
                  floor: float, free_floor: float, hit_weight: float,
                  nohit_weight: float | None) -> dict[str, np.ndarray]:  # fmt: skip
    """`grids` with P_c raised to `floor` (falling with the passes' e towards `free_floor`) in
    the `sheet_cells`, and the mirror compensated there (see the module docstring). `grids`'
    counts are the measured ones; the mirror the one the kernel reads (after `sheeted`)."""
    sheet = sheet_cells(grids, mask)
    if not sheet.any():
        return grids
    e = np.ones(int(sheet.sum())) if free is None else np.asarray(free, np.float64)[sheet]
    lift = np.maximum(free_floor + (floor - free_floor) * e, 1e-3)
    counts = np.array(grids["counts"], np.float32)
    counts[sheet] = np.maximum(counts[sheet], lift.astype(np.float32))
    out = dict(grids, counts=counts)
    if nohit_weight is not None and nohit_weight != hit_weight:
        unseen = sheet & unseen_cells(grids)
        if unseen.any():
            m = np.array(grids["mirror"], np.float32)
            m[unseen] = sharpened(m[unseen], float(nohit_weight) / float(hit_weight))
            out["mirror"] = m
    return out


def sheet_lifted(grids: dict[str, np.ndarray], mask: np.ndarray, rule, experts: list[str],
                 free: np.ndarray | None) -> dict[str, np.ndarray]:  # fmt: skip
    """At weight 0 (the caller's test), `grids` with the count floor `fusion.count_floor_sheet`
    on the hits' thin sheet (`fusion_floor.sheet_floored`), after `sheeted` and the passes."""
    from functools import partial

    from hfrecon import expert_calibration

    outer = expert_calibration.inner(rule)
    inner = outer.rule.for_prior_weight(0.0)  # a SpatialRule with sheet_floor: a weighted floor
    kw = inner.keywords if isinstance(inner, partial) else {}
    if not {"counts", "mirror", "hilbert"} <= set(experts) or not kw:
        return grids
    return sheet_floored(grids, mask, free, floor=float(outer.sheet_floor),
                         free_floor=float(kw.get("free_floor", 0.0)),
                         hit_weight=float(kw.get("mirror_weight", 1.0)),
                         nohit_weight=kw.get("mirror_weight_nohit"))  # fmt: skip


def prior_out_inputs(grids: dict[str, np.ndarray], mask: np.ndarray, rule, experts: list[str],
                     prior_weight: float, free: np.ndarray | None):  # fmt: skip
    """`fusion.fuse`'s (grids, free) after its weight-0 steps (prior left out; at any other weight
    as they are): no passes on the never-seen side (a `SpatialRule`'s `unpassed`,
    `fusion.free_pass_unseen_unexplained` false: `unseen_unpassed`), then the sheet's count
    floor (`sheet_floor`, `fusion.count_floor_sheet`: `sheet_lifted`)."""
    from hfrecon import expert_calibration

    outer = expert_calibration.inner(rule)
    if prior_weight != 0.0:
        return grids, free
    if getattr(outer, "unpassed", False) and free is not None:
        free = unseen_unpassed(free, grids["hilbert"])
    if getattr(outer, "sheet_floor", None) is not None:
        grids = sheet_lifted(grids, mask, rule, experts, free)
    return grids, free
