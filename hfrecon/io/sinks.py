"""Output sinks behind one interface. The pipeline hands every sink each FrameResult, then the
final result; a sink that streams a file writes it under `.partial` and renames it in `finish`,
and `abort` (on an interrupt or error) removes what it had started."""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np

from hfrecon.atomic import commit_written, discard_partial, npy_deflated, npz_bytes, write_partial
from hfrecon.io.final_ahead import Background, Prefix, write_prefix
from hfrecon.types import FrameResult, Mesh

if TYPE_CHECKING:
    from hfrecon.io.final_ahead import Part
    from hfrecon.meshing import Mesher
    from hfrecon.types import GridSpec

CLOCK = time.perf_counter  # of `CompositeSink.timings_s`; benchmarks may set time.thread_time


@runtime_checkable
class Sink(Protocol):
    """What the pipeline writes to."""

    def write(self, result: FrameResult) -> None:
        """Take one frame's result (grids, mesh and completion only on output frames)."""

    def finish(self, final: FrameResult) -> None:
        """Take the final result and complete the outputs (rename partial files)."""

    def abort(self) -> None:
        """Drop whatever was started; never raises."""


# A sink may say `reads_frames = False` (it reads only the final result, as the grid files: with
# none reading frames, no outputs before the final) or `replaces_last` (none on the last frame).


class NullSink:
    """A sink that ignores everything (what `--no-rerun` and tests use instead of branches)."""

    def write(self, result: FrameResult) -> None:
        """Ignore the frame."""

    def finish(self, final: FrameResult) -> None:
        """Nothing to complete."""

    def abort(self) -> None:
        """Nothing to drop."""


class CompositeSink:
    """Several sinks as one; `timings_s` holds the seconds each sink spent, by name.

    With `behind` (the default), each sink marked `write_behind` (the viewers' .rrd and .mcap)
    is handed every frame and the final result, in order, on a writer thread of its own
    (`_Writer`), so the frame loop does not wait for them; the others are called on the
    caller's thread. Each sink sees the same calls in the same order either way, so the files
    are the same bytes (the frame results are never changed after they are handed out)."""

    def __init__(self, sinks: Mapping[str, Sink], *, behind: bool = True) -> None:
        self.sinks = dict(sinks)
        self.timings_s = {name: 0.0 for name in self.sinks}
        flagged = [n for n, s in self.sinks.items() if getattr(s, "write_behind", False)]
        self.behind = flagged if behind else []
        self._writers: dict[str, _Writer] = {}
        kinds = [(s, getattr(s, "reads_frames", True)) for s in self.sinks.values()]
        self.reads_frames = any(r for _, r in kinds)
        self.replaces_last = all(getattr(s, "replaces_last", not r) for s, r in kinds)

    def _timed(self, name: str, call: Callable[[], None]) -> None:
        t0 = CLOCK()
        call()
        self.timings_s[name] += CLOCK() - t0

    def _queue(self, kind: str, result: FrameResult) -> None:
        if not self.behind:
            return
        if not self._writers:
            self._writers = {n: _Writer(n, self.sinks[n], self._timed) for n in self.behind}
        for writer in self._writers.values():
            writer.put(kind, result)  # raises a writer's error, if it had one

    def write(self, result: FrameResult) -> None:
        """Write to every sink in order (the write-behind ones through the writer thread)."""
        self._queue("write", result)
        for name, sink in self.sinks.items():
            if name not in self.behind:
                self._timed(name, lambda sink=sink: sink.write(result))

    def prepare(
        self, grids: Mapping[str, np.ndarray], *, spec: GridSpec | None = None,
        mesh: Mesh | None = None, target: Mesh | None = None, mask: np.ndarray | None = None,
    ) -> None:  # fmt: skip
        """Hand parts of the final result known before it to the sinks; may be called from
        another thread than the other calls. The final fusion's experts' grids (no mesh) go
        to each sink's `prepare` (`GridFileSink.prepare`); every part (the grids over `spec`,
        the final scene mesh, the files' target mesh and its mask) to each sink's `ahead`
        (`final_ahead.Part`: what its finish computes of them, made ahead)."""
        from hfrecon.io.final_ahead import Part

        meshes = mesh is not None or target is not None
        part = Part(grids=dict(grids), spec=spec, mesh=mesh, target=target, mask=mask)
        for sink in self.sinks.values():
            prepare = getattr(sink, "prepare", None)
            if prepare is not None and not meshes:
                prepare(grids)
            ahead = getattr(sink, "ahead", None)
            if ahead is not None:
                ahead(part)

    def finish(self, final: FrameResult) -> None:
        """Finish every sink: the write-behind ones on their writer thread, the ones marked
        `finish_beside` (the grid files: zlib and marching cubes release the GIL) on a thread
        each, the others in order on this thread. Every sink has finished (or failed) before
        this returns or raises; an error on this thread (an interrupt too) is raised first,
        then the writer's, then a beside thread's in sink order."""
        here = [n for n in self.sinks if n not in self.behind]
        beside = [n for n in here if getattr(self.sinks[n], "finish_beside", False)]
        if beside == here:
            beside = beside[1:]  # the first one runs here: nothing to wait for idly
        errors: dict[str, BaseException] = {}

        def run(name: str) -> None:
            try:
                self._timed(name, lambda: self.sinks[name].finish(final))
            except BaseException as e:  # noqa: BLE001 - re-raised in the caller below
                errors[name] = e

        threads = [threading.Thread(target=run, args=(n,), name=f"hfrecon-{n}") for n in beside]
        try:
            self._queue("finish", final)
            for th in threads:
                th.start()
            for name in here:
                if name not in beside:
                    self._timed(name, lambda name=name: self.sinks[name].finish(final))
        finally:
            for th in threads:
                if th.ident is not None:
                    th.join()
            for writer in self._writers.values():
                writer.close()
        for writer in self._writers.values():
            if writer.error is not None:
                raise writer.error
        for name in beside:
            if name in errors:
                raise errors[name]

    def abort(self) -> None:
        """Stop the writer threads (what they still held is dropped), then abort every sink (each
        one's abort never raises)."""
        try:
            for writer in self._writers.values():
                writer.close(drop=True)
        finally:
            for sink in self.sinks.values():
                sink.abort()


_CLOSE = ("close", None)


class _Writer:
    """A daemon thread that hands ("write" | "finish", result) to one sink in order. After the
    sink raised (`error`), what is still queued is dropped; `put` then raises that error in the
    caller (the run aborts). A bounded queue: the frame loop waits when `depth` results are
    pending (the output frames hold whole grids)."""

    def __init__(self, name: str, sink: Sink, timed, depth: int = 8) -> None:
        self.name, self.sink, self.timed = name, sink, timed
        self.queue: queue.Queue = queue.Queue(maxsize=depth)
        self.error: BaseException | None = None
        self.dropping = False
        self.thread = threading.Thread(target=self._run, name=f"hfrecon-{name}", daemon=True)
        self.thread.start()

    def _run(self) -> None:
        while True:
            kind, result = self.queue.get()
            if kind == "close":
                return
            if self.error is not None or self.dropping:
                continue
            call = self.sink.write if kind == "write" else self.sink.finish
            try:
                self.timed(self.name, lambda call=call, r=result: call(r))
            except BaseException as e:  # noqa: BLE001 - raised in the caller by put/finish
                self.error = e

    def put(self, kind: str, result: FrameResult) -> None:
        if self.error is not None:
            raise self.error
        if not self.thread.is_alive():
            raise RuntimeError(f"the {self.name} sink's writer thread has stopped")
        self.queue.put((kind, result))

    def close(self, *, drop: bool = False) -> None:
        """Let the thread finish what is queued (or drop it) and wait for it; idempotent."""
        if self.thread.is_alive():
            self.dropping = self.dropping or drop
            self.queue.put(_CLOSE)
            self.thread.join()


def _join_through_interrupts(thread: threading.Thread) -> None:
    """Wait for `thread` even through a second Ctrl-C (the run is unwinding from the first)."""
    while thread.is_alive():
        try:
            thread.join()
        except BaseException:  # noqa: BLE001, S112 - the first interrupt is the one raised
            continue


def _same_npy(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether two arrays have the same .npy bytes (dtype, shape, C order, values)."""
    a, b = np.asarray(a), np.asarray(b)
    same = a.dtype == b.dtype and a.shape == b.shape and a.flags.c_contiguous
    return same and b.flags.c_contiguous and np.array_equal(a, b)


class GridFileSink:
    """Writes the final grids as `<stem>.fused.npz`, the target's mesh as `<stem>.fused.ply`
    (inside the target box + margin, small components dropped, vertex normals), the scene around
    it as `<stem>.scene.ply` (the final mesh less the target's faces)."""

    finish_beside = True  # CompositeSink finishes it on a thread beside the viewer sinks
    reads_frames = False  # only the final result is written

    def __init__(
        self, npz_path: Path, ply_path: Path, workspace, *, mesher: Mesher,
        scene_ply_path: Path | None = None,
    ) -> None:  # fmt: skip
        self.npz_path = Path(npz_path)
        self.ply_path = Path(ply_path)
        name = self.ply_path.name.removesuffix(".fused.ply").removesuffix(".ply")
        self.scene_ply_path = Path(scene_ply_path or self.ply_path.with_name(name + ".scene.ply"))
        self.workspace = workspace
        self.mesher = mesher  # the run's (Mesher.from_config(cfg.meshing))
        self._early: dict[str, tuple[np.ndarray, bytes]] = {}  # name -> (array, its deflate)
        self._early_thread: threading.Thread | None = None
        self._ahead = Background("files")  # `ahead`'s PLYs
        self._mask_ahead = Background("mask")  # `ahead`'s deflate of the target mask
        self._plys: tuple | None = None  # (scene, target, mask) whose PLY partials are written
        self._mask: tuple[np.ndarray, bytes] | None = None  # the target mask and its deflate
        self._prefix: Prefix | None = None  # the npz's first members, written ahead

    def write(self, result: FrameResult) -> None:
        """Only the final result is written."""

    def prepare(self, grids: Mapping[str, np.ndarray]) -> None:
        """Deflate some of the final result's grids before it comes (the map's and the prior's,
        once the final fusion has them), on a thread of its own: `finish` then writes the
        streams of those that are the very same arrays in the final result (the same bytes).
        These first members are written to the npz's partial file then (`write_prefix`)."""
        arrays = {n: np.asarray(g, np.float32) for n, g in grids.items()}
        self._join_early()

        def run() -> None:
            for name, a in arrays.items():
                self._early[name] = (a, npy_deflated(a))
            self._prefix = write_prefix(self.npz_path, arrays, self._early)

        self._early_thread = threading.Thread(target=run, name="hfrecon-npz-early")
        self._early_thread.start()

    def _join_early(self) -> dict[str, bytes]:
        """Wait for the deflates made ahead (`prepare`'s, `ahead`'s mask); `prepare`'s streams
        by name (those it finished)."""
        if self._early_thread is not None:
            _join_through_interrupts(self._early_thread)
            self._early_thread = None
        self._mask_ahead.join()
        return {name: stream for name, (_, stream) in self._early.items()}

    def ahead(self, part: Part) -> None:
        """With the final scene mesh, the target mesh and its mask (`final_ahead.Part`), the
        two PLYs written as partial files and the mask deflated, on a thread of its own:
        `finish` keeps them when the final result has that very scene mesh, the mesher hands
        it that very target mesh and the mask is equal (else it writes them again)."""
        scene, target, mask = part.mesh, part.target, part.mask
        if scene is None or target is None or mask is None:
            return
        mask = np.asarray(mask, bool)

        def deflate() -> None:
            self._mask = (mask, npy_deflated(mask))

        def plys() -> None:
            self._write_plys(target, self._scene(scene))
            self._plys = (scene, target, mask)

        self._mask_ahead.start(deflate)
        self._ahead.start(plys)

    def _write_plys(self, target: Mesh, scene: Mesh) -> None:
        """Both PLYs' partial files (fsynced; renamed by `commit_written`)."""
        from hfrecon.io.ply import ply_bytes
        from hfrecon.meshing import vertex_normals

        ply = ply_bytes(target, vertex_normals(target), comment="hfrecon target mesh")
        write_partial(self.ply_path, ply)
        ply = ply_bytes(scene, comment="hfrecon scene mesh (target cut out)")
        write_partial(self.scene_ply_path, ply)

    def _plys_written(self, final: FrameResult, mask: np.ndarray) -> bool:
        """Whether `ahead` wrote the PLYs of `final` (its scene mesh and the mesher's target
        mesh of its grid, the same objects, with an equal mask)."""
        made = self._plys
        if made is None or final.mesh is not made[0] or not np.array_equal(made[2], mask):
            return False
        assert final.grids is not None and final.grid is not None
        if "fused" not in final.grids:
            return False
        return self.mesher.target(final.grids["fused"], final.grid, mask) is made[1]

    def finish(self, final: FrameResult) -> None:
        """Write the npz (grids, lattice, target) and both PLYs, each atomically: the npz is
        deflated and written on a thread of its own while the meshes are made here, and the
        three files are renamed into place together once all are complete (on an error or an
        interrupt none is, and their partial files are removed). The PLYs `ahead` wrote are
        kept when they are the final result's."""
        spec, grids = final.grid, final.grids
        if spec is None or grids is None:
            raise ValueError("GridFileSink.finish needs the final result (grids and their lattice)")
        mask = self.workspace.target_mask(spec)
        arrays: dict[str, Any] = {n: np.asarray(g, np.float32) for n, g in grids.items()}
        arrays.update(
            origin=np.asarray(spec.origin, np.float64),
            resolution=np.float64(spec.resolution),
            shape=np.asarray(spec.shape, np.int64),
            target_mask=mask,
            T_world_target=np.asarray(self.workspace.target.T_world_target, np.float64),
            target_size=np.asarray(self.workspace.target.size, np.float64),
        )
        paths = [self.npz_path, self.ply_path, self.scene_ply_path]
        errors: list[BaseException] = []

        early = self._join_early()  # streams only of the very arrays written now
        early = {n: b for n, b in early.items() if n in arrays and arrays[n] is self._early[n][0]}
        if self._mask is not None and _same_npy(self._mask[0], mask):
            early["target_mask"] = self._mask[1]  # an equal grid: the same npy bytes

        def npz() -> None:
            try:
                data = npz_bytes(arrays, deflated=early)
                if self._prefix is None or not self._prefix.extend(self.npz_path, data):
                    write_partial(self.npz_path, data)
            except BaseException as e:  # noqa: BLE001 - raised below, on the caller's thread
                errors.append(e)

        thread = threading.Thread(target=npz, name="hfrecon-npz-file")
        thread.start()
        try:
            try:
                self._ahead.join()  # the PLYs `ahead` wrote, while the npz is written
                if not self._plys_written(final, mask):
                    self._write_plys(*self._meshes(final, mask))
            finally:
                thread.join()
            if errors:
                raise errors[0]
            commit_written(paths)
        except BaseException:
            _join_through_interrupts(thread)  # no partial may appear after the clean-up below
            for path in paths:
                discard_partial(path)
            raise

    def _meshes(self, final: FrameResult, mask: np.ndarray) -> tuple[Mesh, Mesh]:
        """(target mesh, scene mesh without the faces inside the target box + margin)."""
        target = empty = Mesh(np.zeros((0, 3)), np.zeros((0, 3), np.int64))
        if final.grids is not None and final.grid is not None and "fused" in final.grids:
            target = self.mesher.target(final.grids["fused"], final.grid, mask)
        return target, self._scene(final.mesh if final.mesh is not None else empty)

    def _scene(self, scene: Mesh) -> Mesh:
        """`scene` without the faces inside the target box + margin."""
        from hfrecon.meshing import crop_faces

        if len(scene.faces):
            inside = self.workspace.target.inside(scene.vertices, self.workspace.margin)
            keep = ~inside[scene.faces].all(axis=1)
            scene = crop_faces(scene, keep)
        return scene

    def abort(self) -> None:
        """Wait for `prepare`'s and `ahead`'s threads; remove the partials they wrote."""
        self._join_early()
        self._ahead.join()
        for path in (self.npz_path, self.ply_path, self.scene_ply_path):
            discard_partial(path)
