"""The count expert's evidence (issue 16): hits per cell of the workspace lattice, counted frame
by frame as the pipeline crops them, each hit also counted at its mirror image across the
target's plane of symmetry (the mirror expert's reflection). `fusion.count_expert` turns the
counts into P_c; `fusion.counts_x_fused` fuses it. Optionally (`fusion.free_pass_cells`), the
rays that crossed a cell of the target region without a return there (`PassTally`, OctoMap's
miss): where many did, a cell without hits is free, not unknown (`fusion.free_evidence`)."""

from __future__ import annotations

import numpy as np

from hfrecon.tally_index import add_box, axis_boxes
from hfrecon.types import GridSpec


class HitCountGrid:
    """Hits (and mirrored hits) per cell of a fixed lattice: cell (i, j, k) spans
    `lower + (i, j, k) * resolution` .. `+ resolution`; points outside it are dropped.
    Memory: one int32 per cell; each `add` costs O(points), not O(cells)."""

    def __init__(
        self,
        *,
        lower: np.ndarray,
        resolution: float,
        shape: tuple[int, int, int],
        reflection: np.ndarray | None,
    ) -> None:
        self.lower = np.asarray(lower, np.float64).reshape(3)
        self.resolution = float(resolution)
        self.shape = tuple(int(n) for n in shape)
        self.reflection = None if reflection is None else np.asarray(reflection, np.float64)
        # float32: whole hits stay exact to 2**24 per cell, FLS arc samples add fractions
        self._hits = np.zeros(self.shape, np.float32)
        self.passes: PassTally | None = None  # the rays without a return (`tallies`)

    def _add_cells(self, points: np.ndarray, weights: np.ndarray | None) -> None:
        idx = np.floor((points - self.lower) / self.resolution).astype(np.int64)
        ok = np.all((idx >= 0) & (idx < np.asarray(self.shape)), axis=1)
        flat = np.ravel_multi_index(tuple(idx[ok].T), self.shape)
        # whole hits: a float32 one (numpy casts the int 1 to it anyway; ~12x faster in add.at)
        one = np.float32(1.0)
        np.add.at(self._hits.reshape(-1), flat, one if weights is None else weights[ok])

    def add(
        self,
        points_world: np.ndarray,
        weights: np.ndarray | None = None,
        origin: np.ndarray | None = None,
    ) -> None:
        """Count these (N, 3) world hits, and their mirror images when a reflection is set;
        `weights` (N,): each point's share of a hit (None: whole hits). With a pass tally and
        the sensor's `origin`, their rays are traced into it too."""
        pts = np.asarray(points_world, np.float64).reshape(-1, 3)
        if len(pts) == 0:
            return
        if self.passes is not None and origin is not None:
            self.passes.add(origin, pts)
        w = None if weights is None else np.asarray(weights, np.float32).reshape(-1)
        self._add_cells(pts, w)
        if self.reflection is not None:
            R = self.reflection
            self._add_cells(pts @ R[:3, :3].T + R[:3, 3], w)

    def free(self, spec: GridSpec) -> np.ndarray | None:
        """The pass tally's `PassTally.free` over `spec`; None without a tally."""
        return None if self.passes is None else self.passes.free(spec)

    @property
    def total(self) -> int:
        """Counted hits (mirror images included) that fell inside the lattice."""
        return int(round(float(self._hits.sum(dtype=np.float64))))

    def counts(self, spec: GridSpec) -> np.ndarray:
        """(nx, ny, nz) float64 counts over `spec`, a grid on this lattice (cells outside it 0)."""
        start = np.rint((spec.lower - self.lower) / self.resolution).astype(np.int64)
        out = np.zeros(spec.shape, np.float64)
        lo = np.maximum(start, 0)
        hi = np.minimum(start + np.asarray(spec.shape), np.asarray(self.shape))
        if np.any(hi <= lo):
            return out
        src = tuple(slice(a, b) for a, b in zip(lo, hi, strict=True))
        dst = tuple(slice(a - s, b - s) for a, b, s in zip(lo, hi, start, strict=True))
        out[dst] = self._hits[src]
        return out


class PassTally:
    """Per cell of a sub-lattice (the target region), the rays that crossed it without a return
    there: the segment from the sensor to each hit, up to `stop` metres short of the hit (the
    range noise), each ray counting a cell once. `passes(spec)` adds the tally at every cell's
    mirror image (the counts' reflection). Memory: one float32 per region cell."""

    def __init__(
        self, region: GridSpec, stop: float, reflection: np.ndarray | None, cells: float = 1.0
    ) -> None:
        if not cells > 0:
            raise ValueError(f"the passes for 1/e must be > 0, got {cells}")
        self.region, self.stop, self.cells = region, float(stop), float(cells)
        self.reflection = None if reflection is None else np.asarray(reflection, np.float64)
        self._passes = np.zeros(region.shape, np.float32)
        self._index: dict[tuple, list[tuple]] = {}  # per sub-grid: `_look_up`'s

    def add(self, origin_world: np.ndarray, points_world: np.ndarray) -> None:
        """Trace the rays from `origin_world` (3,) to these (N, 3) world hits."""
        trace_passes(origin_world, points_world, self.region.lower, self.region.resolution,
                     self.stop, self._passes)  # fmt: skip

    def passes(self, spec: GridSpec) -> np.ndarray:
        """(nx, ny, nz) float64 passes over `spec` (same lattice), mirrored passes added, in
        the cells of the region (0 outside it: the target mask lies in it)."""
        out = np.zeros(spec.shape, np.float64)
        found = self._region_passes(spec)
        if found is not None:
            out[found[0]] = found[1]
        return out

    def _region_passes(self, spec: GridSpec) -> tuple[tuple[slice, ...], np.ndarray] | None:
        """Where in `spec` the region's cells lie (slices) and their passes there, mirrored
        passes added (float64); None when they do not meet."""
        res = self.region.resolution
        start = np.rint((self.region.lower - spec.lower) / res).astype(np.int64)
        lo = np.maximum(start, 0)
        hi = np.minimum(start + np.asarray(self.region.shape), np.asarray(spec.shape))
        if np.any(hi <= lo):
            return None
        sub = GridSpec(spec.origin + lo * res, res, tuple(int(n) for n in hi - lo))  # pyright: ignore[reportArgumentType]
        key = (tuple(sub.origin.tolist()), sub.shape)
        if key not in self._index:  # the same cells every output frame: look them up once
            whole = not np.any(lo - start) and np.array_equal(hi - lo, self.region.shape)
            self._index = {key: self._look_up(sub, whole)}
        flat = self._passes.reshape(-1)
        vals = np.zeros(int(np.prod(sub.shape)), np.float64)
        for ok, idx in self._index[key]:
            if isinstance(ok, str):  # "box" (`tally_index.axis_boxes`): the same sums by slices
                add_box(vals.reshape(sub.shape), self._passes, idx)
            elif ok is None:  # every cell, in order (the sub-grid is the region): no gather
                vals += flat
            elif ok is True:  # every cell inside: no mask
                vals += flat[idx]
            else:
                vals[ok] += flat[idx]
        return tuple(slice(a, b) for a, b in zip(lo, hi, strict=True)), vals.reshape(sub.shape)

    def _look_up(self, sub: GridSpec, whole: bool) -> list[tuple]:
        """Per term (the cells themselves, then their mirror images), where the tally is read
        for `sub`'s cells: box slices where `axis_boxes` finds them, else `_lookup`'s."""
        maps = [(np.eye(3), np.zeros(3))]
        if self.reflection is not None:
            maps.append((self.reflection[:3, :3], self.reflection[:3, 3]))
        found: list[tuple] = []
        centres = None
        for n, (R, t) in enumerate(maps):
            box = axis_boxes(sub, self.region, R, t)
            if box is not None:
                found.append(("box", box))
                continue
            if n == 0 and whole:  # the sub-grid is the region, cell for cell
                found.append((None, np.zeros(0, np.int64)))
                continue
            centres = sub.centres() if centres is None else centres
            found.append(_lookup(self.region, centres if n == 0 else centres @ R.T + t))
        return found

    def free(self, spec: GridSpec) -> np.ndarray:
        """e = exp(-passes / cells) over `spec`, float32: 1 where no ray crossed a cell without
        a return there, -> 0 where many did (the "free" grid of `fusion.counts_x_fused_floor`).
        Only the region's cells are computed: e = exp(-0) = 1 exactly elsewhere."""
        out = np.ones(spec.shape, np.float32)
        found = self._region_passes(spec)
        if found is not None:
            out[found[0]] = np.exp(-found[1] / self.cells).astype(np.float32)
        return out


def tallies(
    workspace, reflection: np.ndarray | None, free_pass: tuple[float, float]
) -> HitCountGrid:
    """The count expert's tallies on `workspace`'s lattice: the hits (over the largest
    workspace) and, when free_pass = (cells, stop) has cells > 0, the rays through the target
    region without a return (its `passes`)."""
    hits = HitCountGrid(lower=workspace.bounds[0], resolution=workspace.resolution,
                        shape=workspace.largest_shape(), reflection=reflection)  # fmt: skip
    cells, stop = (float(x) for x in free_pass)
    if cells > 0:
        hits.passes = PassTally(workspace.target_spec(), stop, reflection, cells)
    return hits


def _lookup(spec: GridSpec, points: np.ndarray) -> tuple[np.ndarray | bool | None, np.ndarray]:
    """`_cells`, with the mask True when every point is inside and None when, moreover, point
    k lies in cell k (so that `passes` adds the tally as it is: the same sums, no gather)."""
    ok, idx = _cells(spec, points)
    if not ok.all():
        return ok, idx
    if len(idx) == _size(spec) and np.array_equal(idx, np.arange(len(idx))):
        return None, idx[:0]
    return True, idx


def _size(spec: GridSpec) -> int:
    return int(np.prod(spec.shape))


def _cells(spec: GridSpec, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The points inside `spec`'s lattice (mask) and the flat index of the cell holding each."""
    idx = np.floor((points - spec.lower) / spec.resolution).astype(np.int64)
    ok = np.all((idx >= 0) & (idx < np.asarray(spec.shape)), axis=1)
    return ok, np.asarray(np.ravel_multi_index(tuple(idx[ok].T), spec.shape), np.int64)


def _pass_kernel():
    """The numba kernel of `trace_passes`, compiled on first use (keeps import light)."""
    global _PASS
    if _PASS is None:
        import math

        import numba

        from hfrecon import jit_signals

        jit_signals.install()  # before the kernel compiles: Ctrl-C waits for numba

        @numba.njit(cache=True)
        def trace(origin, hits, lower, res, shape, stop, out):  # pragma: no cover (numba)
            step = res / 3.0
            for r in range(hits.shape[0]):
                d = hits[r] - origin
                length = math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
                if length <= stop:
                    continue
                u = d / length
                t0, t1 = 0.0, length - stop  # metres along the ray
                for a in range(3):  # clip to the region (slab method)
                    lo = lower[a]
                    hi = lo + shape[a] * res
                    if abs(u[a]) < 1e-12:
                        if origin[a] < lo or origin[a] >= hi:
                            t1 = -1.0
                    else:
                        ta = (lo - origin[a]) / u[a]
                        tb = (hi - origin[a]) / u[a]
                        t0 = max(t0, min(ta, tb))
                        t1 = min(t1, max(ta, tb))
                if t1 < t0:
                    continue
                # samples every `step` from the sensor: the same cells whatever the region
                li, lj, lk = -1, -1, -1
                for s in range(int(math.ceil(t0 / step)), int(math.floor(t1 / step)) + 1):
                    t = s * step
                    i = int(math.floor((origin[0] + t * u[0] - lower[0]) / res))
                    j = int(math.floor((origin[1] + t * u[1] - lower[1]) / res))
                    k = int(math.floor((origin[2] + t * u[2] - lower[2]) / res))
                    if i == li and j == lj and k == lk:
                        continue
                    li, lj, lk = i, j, k
                    if 0 <= i < shape[0] and 0 <= j < shape[1] and 0 <= k < shape[2]:
                        out[i, j, k] += 1.0

        _PASS = trace
    return _PASS


_PASS = None


def trace_passes(
    origin: np.ndarray,
    hits: np.ndarray,
    lower: np.ndarray,
    resolution: float,
    stop: float,
    out: np.ndarray,
) -> None:
    """Add to `out` (a float32 lattice from `lower` at `resolution`), once per ray and cell, the
    rays from `origin` to each of the (N, 3) world `hits` that crossed the cell before `stop`
    metres short of their hit: the rays that went through a cell without a return there."""
    pts = np.ascontiguousarray(np.asarray(hits, np.float64).reshape(-1, 3))
    if len(pts) == 0:
        return
    _pass_kernel()(
        np.ascontiguousarray(np.asarray(origin, np.float64).reshape(3)),
        pts,
        np.asarray(lower, np.float64).reshape(3),
        float(resolution),
        np.asarray(out.shape, np.int64),
        float(stop),
        out,
    )
