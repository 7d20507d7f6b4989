"""The tie order of the cells no expert has information on (issue 16), in parts (issue 18).

`fusion.tie_break` is `apply(fused, parts_of(counts, mask, length))`: the parts that read no
fused grid (`parts_of`: the mask's box, the mask and the hits over it; `distances`: the two
distance transforms, most of the time) can be made ahead of the final fused grid
(`hfrecon.tie_ahead`), and `apply` does the steps on the fused grid, reading the transforms only
where it needs them. One implementation for both paths, so the same bits either way."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from hfrecon.types import mask_box

TIE_EPS = 2e-4  # the tie-break's largest step: far below any level's margin, above float32's
TIE_KEEP = 1  # cells: every corner of a cube marching cubes can cross (a level above 0.5)


@dataclass(frozen=True)
class TieParts:
    """What `fusion.tie_break` reads besides the fused grid, but its distance transforms
    (`distances`); `box` None: the order leaves the grid as it is (no tie-break rule, no count
    expert, an empty mask or no hit in it)."""

    box: tuple[slice, ...] | None
    length: float = 0.0
    inside: np.ndarray | None = None  # the mask over the box
    hits: np.ndarray | None = None  # the cells with a hit over the box


def parts_of(counts: np.ndarray, mask: np.ndarray, length: float) -> TieParts:
    """`fusion.tie_break`'s parts: the mask's box padded by 6 `length` + TIE_KEEP cells (beyond:
    < exp(-6)), the mask and the hits over it; `box` None when it leaves the grid as it is."""
    pad = int(np.ceil(6.0 * length)) + TIE_KEEP if length > 0 else 0
    box = mask_box(mask, pad)
    if box is None or not length > 0:
        return TieParts(None)
    inside = np.asarray(mask[box], bool)
    hits = np.asarray(counts[box]) > 0
    if not hits[inside].any():
        return TieParts(None)
    return TieParts(box, float(length), inside, hits)


def distances(parts: TieParts) -> tuple[np.ndarray, np.ndarray]:
    """`fusion.tie_break`'s two distance transforms over the box (cells): to the nearest hit,
    to the nearest cell outside the mask."""
    from hfrecon.distance import distance_to_zero  # scipy's distance_transform_edt's values

    assert parts.hits is not None and parts.inside is not None
    return distance_to_zero(~parts.hits), distance_to_zero(parts.inside)


def apply(fused: np.ndarray, parts: TieParts, dist: Callable[[], tuple] | None = None):
    """`fusion.tie_break`'s order of `fused` from its parts (`parts_of`) and `dist` (a call that
    gives `distances(parts)`, made ahead; None: made here, when they are read). The one
    implementation: `fusion.tie_break` calls it with `dist` None."""
    from scipy.ndimage import maximum_filter

    if parts.box is None:
        return fused
    assert parts.inside is not None
    keep, length, inside = TIE_KEEP, parts.length, parts.inside
    out = np.array(fused, dtype=np.float32)
    sub = out[parts.box]  # a view: the low cells change in `out`
    near = maximum_filter(sub > 0.5, size=2 * keep + 1, mode="constant", cval=False)
    low = inside & ~np.asarray(near, bool) & (sub < 0.5)
    d_hit, d_box = distances(parts) if dist is None else dist()
    d_hit, d_box = d_hit[low], d_box[low]
    s = 0.5 * (np.exp(-d_hit / length) + 1.0 - np.exp(-d_box / length))  # at the low cells
    sub[low] = sub[low] * (1.0 - TIE_EPS * (1.0 - s))
    return out
