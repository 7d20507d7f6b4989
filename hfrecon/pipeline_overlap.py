"""The output frames' late work on threads of their own (issue 18: the second core in one run).

An output frame's work splits in two. What reads the state the frame loop goes on changing (the
Hilbert map's grid, the mirror's grid read from it, the hit counts, the pass tally, the target
cloud that the prior is fed) is taken by the frame loop at that frame. What needs only those
snapshots (the prior run: its gate, encoding, P_g and samples; the fusion; the meshing) is a
job for `OutputQueue`'s two worker threads (the prior run and the fusion on one, the meshing
on the other; the final prior run on a third, applied in its place), which run the jobs in
frame order, while the loop goes on with the next frames' map updates. Results are handed on
in frame order by the loop's own thread, each once its job (and every job before it) has
finished, so the sinks and the
`on_frame` callback see what they saw without the queue. Every input of a job is fixed when it
is queued (snapshots, the run's seed and generator), and the jobs run one after another, so the
outputs are the same bytes as the inline order (tests/test_pipeline_overlap.py).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from typing import TYPE_CHECKING, TypeVar

import numpy as np

from hfrecon import fusion, fusion_blind, tie_ahead
from hfrecon.types import FrameResult, GridSpec

if TYPE_CHECKING:
    from hfrecon.pipeline_parts import Timer

Job = Callable[[], object]
T = TypeVar("T")
UNKNOWN = 0.5  # an expert's value where it knows nothing


def run_jobs(jobs: Sequence[Job | None]) -> None:
    """Run each job in order (None is skipped)."""
    for job in jobs:
        if job is not None:
            job()


class OutputQueue:
    """Two worker threads for the output frames' jobs, one after the other in frame order: the
    first runs each frame's early jobs (the prior run, the fusion), the second its late ones
    (the meshing), each frame's after its own early ones, so that frame k is meshed while frame
    k + 1 is fused. Frame results are handed on in order. A third runs the final prior run
    (`ahead`) beside the last frames' fusions; its answer is applied in its place in order.

    `depth` bounds the output frames whose jobs are queued or running (each holds its snapshot
    grids, ~16 bytes a workspace cell: 0.13 GB on b737-port-far-yaw's 8.3 M cells): the frame
    loop waits for the oldest when one more would exceed it."""

    DEPTH = 2  # output frames queued or running at most (workspace.check_memory counts them)

    def __init__(self, depth: int = DEPTH) -> None:
        import torch

        self.depth = max(1, int(depth))
        n = torch.get_num_threads()  # OpenMP keeps the count per thread: the workers get ours
        self._pools = [
            ThreadPoolExecutor(
                max_workers=1,
                thread_name_prefix=f"hfrecon-{name}",
                initializer=torch.set_num_threads,
                initargs=(n,),
            )
            for name in ("output", "mesh", "prior")
        ]
        self._pending: deque[tuple[FrameResult, Future | None]] = deque()
        self._runs: Future | None = None  # the last prior run queued (`started`)
        self.waits = 0  # times the frame loop waited for a job (the depth was reached)

    def run(self, early: Sequence[Job | None], late: Sequence[Job | None] = ()) -> Future | None:
        """Queue `early` after every early job so far, `late` after every late job so far and
        after these early ones; the future of the last of them (None: no job)."""
        early, late = [j for j in early if j is not None], [j for j in late if j is not None]
        first = self._pools[0].submit(run_jobs, early) if early else None
        if not late:
            return first

        def after() -> None:
            if first is not None:
                first.result()  # its error is this job's
            run_jobs(late)

        return self._pools[1].submit(after)

    def started(self, jobs: Sequence[Job | None]) -> list[Job]:
        """`jobs` queued on the first worker now (a prior run, before the frame loop takes the
        frame's snapshot grids), as a job for the frame's early list that returns when they
        have run (their error is its error); nothing when there is no job."""
        future = self.run(jobs)
        if future is None:
            return []
        self._runs = future
        return [future.result]

    def ahead(self, job: Callable[[], T]) -> Callable[[], T]:
        """`job` (the final prior run's answer, which reads nothing that a fusion or a meshing
        writes) started now on the third worker, once the prior runs queued so far have run
        (never two runs at once), instead of behind the output frames' fusions on the first:
        a call that waits for its answer (its error is the call's)."""
        before = self._runs

        def after() -> T:
            if before is not None:
                before.result()  # its error is this job's
            return job()

        return self._pools[2].submit(after).result

    def submit(
        self, result: FrameResult, early: Sequence[Job | None], late: Sequence[Job | None] = ()
    ) -> None:
        """Queue a frame's result, to be handed on once its jobs (if any) have run."""
        self._pending.append((result, self.run(early, late)))

    def ready(self, *, wait: bool = False) -> list[FrameResult]:
        """The results that can be handed on now, in frame order: those whose own and earlier
        jobs have finished (with `wait`, all of them). A job's error is raised here."""
        out = []
        while self._pending:
            result, future = self._pending[0]
            if future is not None and not future.done():
                jobs = sum(f is not None for _, f in self._pending)
                if not wait and jobs <= self.depth:
                    break
                self.waits += 1
            if future is not None:
                future.result()
            self._pending.popleft()
            out.append(result)
        return out

    def close(self, *, cancel: bool = False) -> None:
        """Wait for the workers to end (with `cancel`, after their running jobs only); safe to
        call again."""
        if cancel:
            self._pending.clear()
        for pool in self._pools:
            pool.shutdown(wait=True, cancel_futures=cancel)


def take_grids(pipe, spec: GridSpec, t: Timer) -> dict[str, np.ndarray | None]:
    """What the frame loop changes, over `spec`, now: the Hilbert grid, the mirror's and
    the counts' (None: not an expert) and the pass tally's free grid."""
    sl = pipe.workspace.target_slices(spec)
    with t("hilbert_query"):
        hilbert = np.asarray(pipe.hilbert.query_grid(spec), np.float32)
    taken: dict[str, np.ndarray | None] = {"hilbert": hilbert}
    taken["mirror"] = taken["counts"] = taken["free"] = None
    if pipe.mirror is not None:
        from hfrecon.mirror import Mirror

        with t("mirror"):
            mirror = np.full(spec.shape, UNKNOWN, np.float32)
            if isinstance(pipe.mirror, Mirror):  # reuses the Hilbert grid just queried
                mirror[sl] = pipe.mirror.from_grid(
                    pipe.hilbert, hilbert, spec, sl, pipe.target, *pipe.symmetry
                )
            else:
                tspec = pipe.workspace.target_spec()
                mirror[sl] = pipe.mirror(pipe.hilbert, tspec, pipe.target, *pipe.symmetry)
        taken["mirror"] = mirror
    if pipe.hit_counts is not None:
        hits = pipe.hit_counts.counts(spec)
        taken["counts"] = fusion.count_expert(hits, pipe.count_scale)
        with t("fusion"):  # the pass tally's part of the fusion
            taken["free"] = pipe.hit_counts.free(spec)
    return taken


def retake(pipe, spec: GridSpec, t: Timer) -> dict[str, np.ndarray | None]:
    """`take_grids` now, or the last output frame's taken grids when the map has not changed
    since (the same Hilbert updates and lattice: only a prior run came in between, as at the
    final result right after the last output frame). Those arrays are the same values and are
    never written to after they are taken, so the outputs are the same bytes."""
    key = (pipe._updates, spec.shape, tuple(spec.origin))
    last = getattr(pipe, "_last_taken", None)
    if last is not None and last[0] == key:
        return last[1]
    taken = take_grids(pipe, spec, t)
    pipe._last_taken = (key, taken)
    return taken


def mesh_and_order(
    pipe, t: Timer, grids: dict, spec: GridSpec, final: bool, ties: tie_ahead.Ahead | None = None
) -> tuple:
    """(the mesh of `grids["fused"]`, its tie order `fusion.order_ties` when `final`, else
    None): with `pipe.threads` the order on a thread beside the meshing. Neither reads what the
    other makes (the order changes no mesh), so the bits are the same either way. When `final`
    and the grid files' sink meshes through `pipe._target_meshes` (`final_mesh.for_files`),
    the target's mesh is made after the scene's, still beside the order (the same mesh).
    `ties`: the order's parts that read no fused grid, started ahead (`tie_ahead.start`).
    With `pipe._prepare` (the sinks' `prepare`, threads on) the final surface grid and scene
    mesh, then the target mesh, are handed to the sinks as soon as they are made, before the
    order ends (`io.final_ahead`: the sinks make their finish's parts of them ahead)."""
    from hfrecon.threads import overlapped

    meshes = getattr(pipe, "_target_meshes", None) if final else None
    prepare = getattr(pipe, "_prepare", None) if final else None

    def mesh():
        with t("meshing"):
            scene = pipe.mesher(grids["fused"], spec)
            if prepare is not None:  # the viewers' final layer and mesh, ahead of the order
                prepare({"fused": grids["fused"]}, spec=spec, mesh=scene)
            if meshes is not None:
                mask = pipe.workspace.target_mask(spec)
                target = meshes.make(grids["fused"], spec, mask)
                if prepare is not None:  # the grid files' PLYs, ahead of the order
                    prepare({}, spec=spec, mesh=scene, target=target, mask=mask)
            return scene

    def order():
        with t("fusion"):
            mask = pipe.workspace.target_mask(spec)
            return tie_ahead.order_ties(pipe.rule, grids["fused"], grids, mask, ties)

    ordered, mesh = overlapped([order if final else None, mesh], threads=pipe.threads)
    if meshes is not None and ordered is not None:
        meshes.same_mesh(grids["fused"], ordered)
    return mesh, ordered


def tie_ordered(pipe, t: Timer, grids: dict, spec: GridSpec, ordered=None) -> dict:
    """`grids` with the fused grid in its tie order (`ordered`: made already)."""
    if ordered is None:
        with t("fusion"):
            mask = pipe.workspace.target_mask(spec)
            ordered = fusion.order_ties(pipe.rule, grids["fused"], grids, mask)
    return grids if ordered is grids["fused"] else grids | {"fused": ordered}


def with_prior(pipe, spec: GridSpec, taken: dict) -> tuple[dict, set, np.ndarray | None]:
    """Every expert's (nx, ny, nz) float32 grid over `spec` (the taken ones and the prior's
    now), the names of those that carry information (a prior that has not run yet is all
    UNKNOWN and is not fused), and the free grid."""
    grids = {"hilbert": taken["hilbert"]}
    known = {"hilbert"}
    prior = np.full(spec.shape, UNKNOWN, np.float32)
    if pipe.prior_state is not None:
        prior[:] = 0.0  # the target lies in its a-priori box, so not outside it
        prior[pipe.workspace.target_slices(spec)] = pipe.prior_state.grid
        known.add("prior")
    grids["prior"] = prior
    for name in ("mirror", "counts"):
        if taken[name] is not None:
            grids[name] = taken[name]
            known.add(name)
    return grids, known, taken["free"]


def fuse_taken(pipe, t: Timer, spec: GridSpec, taken, *, final: bool = False) -> dict:
    """The fusion of the taken grids with the prior's now (nothing when nothing changed); for
    the `final` result its experts' grids go to `pipe._prepare` (the sinks' `prepare`, set by
    `run` with threads: the files' writer deflates them while the final result is made), and
    the blind cells' flow starts beside the fusion (`fusion_blind.plan_ahead`, with threads)."""
    state = pipe.prior_state  # the one this frame reads: a later job may replace it
    if taken is None:
        return dict(state=state)
    grids, known, free = with_prior(pipe, spec, taken)
    plan = fusion_blind.plan_ahead(pipe, state, grids, spec, t) if final else None
    with t("fusion"):
        mask = pipe.workspace.target_mask(spec)
        experts = [e for e in pipe.experts if e in known]
        weight = float(getattr(state, "weight", 1.0))  # the gate's (issue 17)
        if "prior" not in pipe.experts:  # the user left it out: fused as the gate leaves it out
            weight = 0.0
        fused = fusion.fuse(grids, mask, pipe.rule, experts, prior_weight=weight, free=free)
    prepare = getattr(pipe, "_prepare", None)
    if final and prepare is not None:
        prepare(dict(grids), spec=spec)
    return dict(state=state, grids=grids, fused=fused, plan=plan)
