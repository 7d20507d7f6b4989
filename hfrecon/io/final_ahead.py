"""The sinks' finish made ahead (issue 18, the last serial step after the final tie order).

With `output.threads` the pipeline hands the sinks the parts of the final result as soon as each
exists (`CompositeSink.prepare`): the experts' grids after the final fusion, then the fused
surface grid and the scene mesh after the final meshing, then the target mesh, all before the
final tie order ends. Each sink then computes on a thread of its own what its finish would
compute from those parts (the viewers' picked cells and the mesh's normals, the grid files'
PLYs), and its finish takes a part made ahead only where the final result holds the very same
input, checked there: the grids by their picked cells (`Picks`: the same cells above the
threshold with the same bits), the meshes by identity. Anything else is computed in the finish
as before, so the files are the same bytes either way; the calls to the viewers' SDKs and the
order of every write and rename are the finish's own, unchanged."""

from __future__ import annotations

import io
import os
import threading
import zipfile
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from hfrecon.atomic import fsync_quietly, partial_path, write_partial

if TYPE_CHECKING:
    from hfrecon.io.display import CellPicker
    from hfrecon.types import GridSpec, Mesh


@dataclass(frozen=True)
class Part:
    """Some of the final result before it exists: grids by name (over `spec`), the final scene
    mesh (`FrameResult.mesh`), the grid files' target mesh of the final grid and its mask."""

    grids: Mapping[str, np.ndarray] = field(default_factory=dict)
    spec: GridSpec | None = None
    mesh: Mesh | None = None
    target: Mesh | None = None
    mask: np.ndarray | None = None


def _key(spec: GridSpec) -> tuple:
    return (tuple(int(s) for s in spec.shape), float(spec.resolution),
            tuple(float(o) for o in spec.origin))  # fmt: skip


@dataclass
class _Picked:
    grid: np.ndarray
    key: tuple
    idx: np.ndarray
    bits: np.ndarray  # the picked values' bits (uint32)
    made: Any  # what the sink derived from the pick


class Picks:
    """A sink's picked cells (`CellPicker.pick`) of grids made ahead, with what the sink derives
    from them (`derive(centres, p, idx, spec)`); `get` hands them out for a grid only when its
    pick is the same: the very array, or the same number of cells above the threshold and the
    same bits at the cells picked ahead (so the same cells, the same values)."""

    def __init__(self, picker: CellPicker, derive: Callable[..., Any]) -> None:
        self.picker, self.derive = picker, derive
        self._made: list[_Picked] = []
        self._lock = threading.Lock()

    def add(self, grid: np.ndarray, spec: GridSpec) -> None:
        """Pick `grid`'s cells now and derive what the sink logs of them."""
        centres, p, idx = self.picker.pick(grid, spec)
        made = self.derive(centres, p, idx, spec)
        bits = np.ascontiguousarray(p, np.float32).view(np.uint32)
        with self._lock:
            self._made.append(_Picked(grid, _key(spec), idx, bits, made))

    def get(self, grid: np.ndarray, spec: GridSpec) -> Any:
        """What `derive` made of `grid`'s pick, from ahead when that pick is `grid`'s own,
        else made now."""
        key = _key(spec)
        with self._lock:
            made = [m for m in self._made if m.key == key]
        for m in made:
            if m.grid is grid:
                return m.made
        if made:
            flat = np.asarray(grid, np.float32).ravel()
            above = int(np.count_nonzero(flat > self.picker.threshold))
            for m in made:
                if above == len(m.idx) and flat.size == m.grid.size:
                    if np.array_equal(flat[m.idx].view(np.uint32), m.bits):
                        return m.made
        return self.derive(*self.picker.pick(grid, spec), spec)


class Background:
    """Tasks started ahead on daemon threads of their own, `nice` nicer than the run's threads
    (`lower_priority`); `join` waits for all of them (through a second Ctrl-C too). A task's
    error is kept (`errors`), not raised: what it made is then missing and the finish makes
    it. The viewers do not wait for theirs (what is not made yet, their finish makes), so
    theirs run nicer; the grid files' finish waits for its PLYs (their partial files)."""

    def __init__(self, name: str, nice: int = 0) -> None:
        self.name, self.nice = name, nice
        self.threads: list[threading.Thread] = []
        self.errors: list[BaseException] = []

    def start(self, task: Callable[[], None]) -> None:
        def run() -> None:
            try:
                if self.nice:
                    lower_priority(self.nice)
                task()
            except BaseException as e:  # noqa: BLE001 - the finish makes the part instead
                self.errors.append(e)

        th = threading.Thread(target=run, name=f"hfrecon-{self.name}-ahead", daemon=True)
        self.threads.append(th)
        th.start()

    def join(self) -> None:
        for th in self.threads:
            while th.is_alive():
                try:
                    th.join()
                except BaseException:  # noqa: BLE001, S112 - the first interrupt is raised
                    continue
        self.threads.clear()


AHEAD_NICE = 5  # how much nicer a thread making parts ahead is than the run's own threads


def lower_priority(by: int = AHEAD_NICE) -> None:
    """Make the calling thread `by` nicer (Linux: a thread has a niceness of its own), so that
    work made ahead takes the cores the run's own steps leave (the final meshing, the tie
    order's distance transforms); nothing where that cannot be done."""
    try:
        tid = threading.get_native_id()
        nice = os.getpriority(os.PRIO_PROCESS, tid)
        os.setpriority(os.PRIO_PROCESS, tid, min(19, nice + by))
    except (AttributeError, OSError):
        pass


def sync_partial(path) -> None:
    """fsync what a streaming writer has written to `path`'s `.partial` so far (the finish's
    own fsync then has only the rest to flush); nothing when it cannot."""
    fsync_quietly(partial_path(path))


@dataclass(frozen=True)
class Prefix:
    """The first bytes of a file's registered partial, written ahead and fsynced."""

    data: bytes

    def extend(self, path, whole: bytes) -> bool:
        """Complete `path`'s partial to `whole` (the rest appended, fsynced) when `whole`
        begins with these bytes; False (nothing written) when it does not."""
        if not whole.startswith(self.data):
            return False
        write_partial(path, whole, keep=len(self.data))
        return True


def write_prefix(path, arrays: Mapping[str, np.ndarray], streams: Mapping) -> Prefix | None:
    """The local entries of `arrays`' members (in order; `streams`: name -> (array, its
    deflate), `GridFileSink.prepare`'s), as `atomic.npz_bytes` writes them at the start of
    an npz whose first members they are, written to `path`'s partial file (fsynced); None
    (no partial file) when one is not the very array deflated or the write fails."""
    from hfrecon import atomic

    if any(n not in streams or streams[n][0] is not a for n, a in arrays.items()):
        return None
    whole = atomic.npz_bytes(dict(arrays), deflated={n: streams[n][1] for n in arrays})
    with zipfile.ZipFile(io.BytesIO(whole)) as zf:
        start = int(getattr(zf, "start_dir"))  # noqa: B009 - the central directory's offset
    try:
        atomic.write_partial(path, whole[:start])
    except Exception:  # noqa: BLE001 - the finish writes the whole file instead
        return None
    return Prefix(whole[:start])
