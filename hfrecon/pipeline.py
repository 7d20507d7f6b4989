"""The frame loop: crop each cloud, update the Hilbert map, re-run the shape prior when the
measured target cloud has grown enough, fuse (seed section 3.3) and mesh on output frames, and
hand every result to the sinks. `run()` reads like the table of contents of a reconstruction."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from typing import TYPE_CHECKING

import numpy as np

from hfrecon import fusion, fusion_blind, pipeline_overlap, tie_ahead
from hfrecon.config import PipelineConfig
from hfrecon.errors import ConfigError, InputError
from hfrecon.fls_mapping import learn_frame
from hfrecon.geometry import TargetFrame, transform_points
from hfrecon.meshing import Mesher
from hfrecon.pipeline_overlap import OutputQueue, fuse_taken, retake, run_jobs, with_prior
from hfrecon.pipeline_parts import (
    PriorSchedule,
    PriorState,
    RunReport,
    Timer,
    gate_line,
    prior_gate,
    prior_grid,
    with_last,
)
from hfrecon.prior_runs import due_job
from hfrecon.types import (
    Frame,
    FrameResult,
    GridSpec,
    MirrorExpert,
    OccupancyMap,
    ShapePriorModel,
)
from hfrecon.workspace import VoxelCloud, Workspace, check_memory

if TYPE_CHECKING:
    from hfrecon.final_mesh import TargetMeshes
    from hfrecon.io.sinks import Sink


class ReconPipeline:
    """Hilbert map everywhere in the workspace, shape prior in the target box, fused per frame."""

    def __init__(
        self,
        *,
        workspace: Workspace,
        hilbert: OccupancyMap,
        prior: ShapePriorModel | None,
        schedule: PriorSchedule,
        rule: fusion.Rule,
        experts: Iterable[str],
        mesher: Mesher,
        mirror: MirrorExpert | None,
        symmetry: tuple[np.ndarray, float],
        min_range: float,
        max_range: float,
        every: int,
        seed: int,
        count_scale: float,
        gate=None,
        threads: bool = False,
        skip_unread: bool = False,
        free_pass: tuple[float, float] = (0.0, 0.3),
    ) -> None:
        self.workspace = workspace
        self.target: TargetFrame = workspace.target
        self.hilbert = hilbert
        self.prior = prior
        self.gate = gate  # hfrecon.prior.gate.PriorGate: the prior's weight per run; None = 1
        self.gate_runs: list[dict] = []  # the gate's decision on every prior run
        self.threads = bool(threads)  # overlap the gate with the model's part (same bits)
        self.skip_unread = bool(skip_unread)  # `run`: no outputs on frames that no sink reads
        self.frames_read = True  # `run` sets it: False when no sink reads a frame's grids
        self.schedule = schedule
        self.rule = rule
        self.experts = list(experts)
        self.mesher = mesher
        self.mirror = mirror
        self.symmetry = (np.asarray(symmetry[0], float), float(symmetry[1]))
        self.min_range, self.max_range = float(min_range), float(max_range)
        self.every = int(every)
        self.seed = int(seed)
        self.count_scale = float(count_scale)
        self.hit_counts = None  # the count expert's evidence (and pass tally), only when fused
        if "counts" in self.experts:
            from hfrecon.counts import tallies
            from hfrecon.mirror import reflection

            plane = reflection(self.target, *self.symmetry)
            self.hit_counts = tallies(workspace, plane, free_pass)
        self.timings_s: dict[str, float] = {}
        self.counts = dict(frames=0, points_in=0, points_kept=0, output_frames=0, prior_runs=0)
        self.counts["prior_skipped"] = 0  # runs due on frames nobody read (`_maybe_run_prior`)
        self.counts |= dict(prior_previews=0, prior_rerun=0)  # previews; the last one in full
        self.scene = VoxelCloud(workspace.resolution)  # what the sonar has seen, for display
        self.target_cloud = VoxelCloud(0.5 * workspace.resolution)  # what the prior encodes
        self.prior_state: PriorState | None = None
        self._slot: tuple[int | None, int, bool] = (None, 0, False)  # n, runs, skipped
        self._last: FrameResult | None = None
        self._updates = 0  # Hilbert updates so far: grids are recomputed only after a change
        self._outputs: tuple | None = None  # (key, grids, mesh) of the last output frame
        self._taken: tuple | None = None  # the key of the last output frame's snapshot grids
        self._state_runs: object = 0  # prior_state's (runs, preview) once every queued run ran
        self._preview: tuple | None = None  # the last run's inputs when it was a preview
        self._queue: OutputQueue | None = None  # `run` with threads: the output frames' jobs
        self._blind_ahead: tuple | None = None  # (key, samples): fusion_blind.ahead's
        self._target_meshes: TargetMeshes | None = None  # the files' mesher (run.py)

    @classmethod
    def from_config(
        cls,
        cfg: PipelineConfig,
        *,
        hilbert: OccupancyMap | None = None,
        prior: ShapePriorModel | None = None,
        mirror: MirrorExpert | None = None,
    ) -> ReconPipeline:
        """Build every stage from a PipelineConfig (validated there); only the experts listed in
        `fusion.experts` are built. `hilbert`/`prior`/`mirror` replace the configured ones
        (tests, notebooks). The memory budget is checked before anything is allocated."""
        t = cfg.target
        if not t.given:
            raise ConfigError("no target box: set target.center and target.size")
        target = TargetFrame.from_pose(t.center, t.rpy_deg, t.size)
        workspace = Workspace.from_config(target, cfg.workspace)
        experts = list(cfg.fusion.experts)
        threads, budget = cfg.output.threads, cfg.workspace.max_memory_gb
        queued = OutputQueue.DEPTH if threads else 0  # the workers' snapshots (and tie_ahead)
        check_memory(workspace, cfg.fusion, budget, snapshots=queued, tie_ahead=threads)
        rule = fusion.rule_from_config(cfg.fusion)
        if hilbert is None:
            from hfrecon.mapping.hilbert import HilbertMap

            hits = cfg.mirror.seabed_source == "hits"  # the map keeps a hit histogram
            hilbert = HilbertMap.from_config(cfg.hilbert, seed=cfg.seed, seabed_hits=hits)
        if "prior" not in experts:
            prior = None
        elif prior is None:
            from hfrecon.prior import ShapePrior

            prior = ShapePrior.from_config(cfg.prior)
        if "mirror" not in experts:
            mirror = None
        elif mirror is None:
            from hfrecon.mirror import Mirror

            mirror = Mirror.from_config(cfg.mirror)
        return cls(
            workspace=workspace,
            hilbert=hilbert,
            prior=prior,
            schedule=PriorSchedule.from_config(cfg.prior, cfg.fusion),
            rule=rule,
            experts=experts,
            mesher=Mesher.from_config(cfg.meshing),
            mirror=mirror,
            symmetry=(np.asarray(t.symmetry_normal), t.symmetry_offset),
            min_range=cfg.workspace.min_range,
            max_range=cfg.workspace.max_range,
            every=cfg.output.every,
            seed=cfg.seed,
            count_scale=cfg.fusion.count_scale,
            gate=prior_gate(cfg, prior),
            threads=cfg.output.threads,
            skip_unread=cfg.output.skip_unread_frames,
            free_pass=(cfg.fusion.free_pass_cells, cfg.fusion.free_pass_stop),
        )

    # --- one frame ---------------------------------------------------------------------------

    def step(self, frame: Frame) -> FrameResult:
        """Process one frame; on every `every`-th frame the prior re-runs if the target cloud
        regrew, and the grids, mesh and completion are filled."""
        index = self.counts["frames"]
        t = Timer(self.timings_s)
        with t("crop"):
            pts, w = self._crop(frame)
        with t("hilbert_update"):  # FLS pings: arc weights and free rays (issue 19)
            self._updates += learn_frame(self, frame, pts, w)
        with t("accumulate"):
            self.workspace.observe(pts)
            self.scene.add(pts)
            self.target_cloud.add(pts[self.target.inside(pts, self.workspace.margin)])
            if self.hit_counts is not None:
                self.hit_counts.add(pts, weights=w, origin=frame.origin_world)
        output = index % self.every == 0  # P_g is only read there, so regrowth is checked there
        run = self._maybe_run_prior(t, final=False, skip=not self.frames_read) if output else None
        output = output and self.frames_read
        result = FrameResult(index, frame, pts, t.step, prior_ran=run is not None)
        jobs = [run, self._gate_line(result)] if run is not None else []
        jobs = jobs if self._queue is None else self._queue.started(jobs)  # before the snapshot
        fuse, mesh = self._fill_outputs(result, t) if output else (None, None)
        self.counts["frames"] += 1
        self._last = result
        if self._queue is None:
            run_jobs([*jobs, fuse, mesh])
        else:  # on the workers, in order; `run` hands the result on when they have run
            self._queue.submit(result, [*jobs, fuse], [mesh])
        return result

    def finish(self) -> FrameResult:
        """The final result: the prior re-run on everything measured, all grids and the mesh."""
        result, jobs, late = self._final_jobs()
        run_jobs([*jobs, *late])
        return result

    def _final_jobs(self) -> tuple[FrameResult, list, list]:
        if self._last is None:
            raise InputError("no frames to process: the log yielded no usable point clouds")
        t = Timer(self.timings_s)
        run = self._maybe_run_prior(t, final=True)
        last = self._last
        prior_ran = run is not None
        result = FrameResult(last.index, last.frame, last.points_world, t.step, prior_ran=prior_ran)
        jobs = [run, self._gate_line(result)] if prior_ran else []
        jobs = jobs if self._queue is None else self._queue.started(jobs)  # before the snapshot
        fuse, mesh = self._fill_outputs(result, t, final=True)
        return result, [*jobs, fuse], [mesh]

    def _gate_line(self, result: FrameResult) -> Callable[[], None]:  # after the prior's job
        return lambda: setattr(result, "prior_gate", gate_line(self.gate_runs))

    def _crop(self, frame: Frame) -> tuple[np.ndarray, np.ndarray | None]:
        """World points within the range limits and the workspace bounds, (N, 3), and their
        weights (None: whole hits)."""
        pts = np.asarray(frame.points, float)
        self.counts["points_in"] += len(pts)
        rng = np.linalg.norm(pts, axis=1)
        keep = (rng >= self.min_range) & (rng <= self.max_range)
        world = frame.points_world()[keep]
        inside = self.workspace.inside(world)
        world = world[inside]
        self.counts["points_kept"] += len(world)
        return world, None if frame.weights is None else frame.weights[keep][inside]

    # --- the prior ---------------------------------------------------------------------------

    def _maybe_run_prior(self, t: Timer, *, final: bool, skip: bool = False):
        """The prior run due now as a job, or None (`prior_runs.due_job`: a preview before
        the final run; at the end a last preview again in full)."""
        return due_job(self, t, final=final, skip=skip)

    def _prior_grid(self, latent: np.ndarray, seen: np.ndarray) -> np.ndarray:
        assert self.prior is not None  # the band's focus (only it reads it): seen + mirrored
        return prior_grid(self.prior, latent, self.workspace, self.schedule,
                          lambda: np.concatenate([seen, self._reflect(seen)]))  # fmt: skip

    def _reflect(self, points_world: np.ndarray) -> np.ndarray:
        from hfrecon.mirror import reflection

        return transform_points(reflection(self.target, *self.symmetry), points_world)

    # --- grids, fusion, mesh -----------------------------------------------------------------

    def _fill_outputs(self, result: FrameResult, t: Timer, final: bool = False):
        """The output frame's two jobs: (the prior's grid and the fusion; the mesh), after its
        grids that the frame loop changes are taken now (a snapshot)."""
        spec = self.workspace.spec()
        key = (self._updates, self._state_runs, spec.shape, tuple(spec.origin))
        inline = self._outputs[0] if self._outputs else None  # all earlier jobs have run
        last = inline if self._queue is None else self._taken
        taken = None if last == key else retake(self, spec, t)  # None: the last's grids
        self._taken = key
        self.counts["output_frames"] += 1
        box: dict = {}  # the first job's answer to the second
        return (
            lambda: box.update(fuse_taken(self, t, spec, taken, final=final)),
            lambda: self._mesh(result, t, final, spec, key, **box),
        )

    def _mesh(self, result, t: Timer, final: bool, spec, key, *, state, grids=None, fused=None,
              plan=None):  # fmt: skip
        """The mesh of the fused grid (the last output frame's when nothing changed), the final
        result's blind-cell prior and tie order, and `result` filled."""
        ordered = None  # the final grid's tie order, when made beside its meshing
        if grids is None:
            assert self._outputs is not None and self._outputs[0] == key
            grids, mesh, fused = self._outputs[1:]  # nothing changed since the last output
            if final and self.schedule.blind is not None:  # the prior in the blind cells
                grids, mesh = fusion_blind.lift_final(self, fused, grids, mesh, spec, t)
        else:
            assert fused is not None
            mask = self.workspace.target_mask(spec)
            if final and self.schedule.blind is not None:  # issue 16, before the one mesh
                fused = fusion_blind.lifted(self, fused, grids, spec, t, plan)
            ties = tie_ahead.start(self, grids, mask) if final else None  # beside the surface
            with t("meshing"):
                grids["fused"] = self.mesher.surface_grid(fused, mask)  # written as meshed
            mesh, ordered = pipeline_overlap.mesh_and_order(self, t, grids, spec, final, ties)
            self._outputs = (key, grids, mesh, fused if self.schedule.blind else None)
        if final:  # the tie order changes no mesh and no P by 1e-4: the final grid only (files)
            grids = pipeline_overlap.tie_ordered(self, t, grids, spec, ordered)
        result.grids, result.grid, result.mesh = grids, spec, mesh
        if state is not None:
            result.completion_world = state.completion_world

    def _expert_grids(self, spec: GridSpec, t: Timer) -> tuple[dict[str, np.ndarray], set]:
        """Every expert's (nx, ny, nz) float32 grid over `spec` now, and the names of those that
        carry information (`pipeline_overlap.take_grids`, then `with_prior`)."""
        return with_prior(self, spec, pipeline_overlap.take_grids(self, spec, t))[:2]

    # --- the loop ----------------------------------------------------------------------------

    def run(
        self,
        source: Iterable[Frame],
        sinks: Sink,
        *,
        max_frames: int | None = None,
        on_frame: Callable[[FrameResult], None] | None = None,
        log_duration_s: float | None = None,
    ) -> RunReport:
        """Process `source` frame by frame into `sinks`, then the final result; on any error or
        interrupt the sinks are aborted (no partial outputs remain). With `threads`, the output
        frames' prior runs, fusion and meshing run on workers (`OutputQueue`) while the loop
        goes on; the sinks and `on_frame` see every result in order, the same bytes. When
        the sinks replace the last frame's outputs with the final result's (`replaces_last`)
        and `skip_unread`, none are made for it (as for a frame no sink reads): its grids are
        empty when it is an output frame."""
        t0, c0 = time.perf_counter(), time.process_time()
        self.frames_read = not self.skip_unread or getattr(sinks, "reads_frames", True)
        first = last = None
        exhausted = True
        queue = self._queue = OutputQueue() if self.threads else None
        self._prepare = getattr(sinks, "prepare", None) if queue else None  # the final's grids

        def hand_on(results: Iterable[FrameResult]) -> None:
            for r in results:
                self._timed(sinks.write, r)
                if on_frame is not None:
                    on_frame(r)

        replaced = self.skip_unread and getattr(sinks, "replaces_last", False)
        try:
            for frame, at_end in with_last(source):
                if max_frames is not None and self.counts["frames"] >= max_frames:
                    exhausted = False
                    break
                if queue is not None:  # the earlier frames' results, once the next frame is
                    hand_on(queue.ready())  # read: after the last one, the final run starts
                at_end = at_end or self.counts["frames"] + 1 == max_frames
                shown = at_end and replaced and self.frames_read  # the final's in its place
                self.frames_read = self.frames_read and not shown
                result = self.step(frame)
                if shown and result.index % self.every == 0:  # an output frame without outputs
                    result.grids = {}  # (the viewers hold it back, then drop it at the end)
                first = frame.stamp_ns if first is None else first
                last = frame.stamp_ns
                if queue is None:
                    hand_on([result])
            if queue is None:
                final = self.finish()
            else:  # the last frames go to the sinks while the final result is computed (its
                # prior run on a worker of its own now, beside the last frame's fusion)
                final, jobs, late = self._final_jobs()
                done = queue.run(jobs, late)
                assert done is not None
                hand_on(queue.ready(wait=True))
                done.result()
            self._timed(sinks.finish, final)
        except BaseException:
            if queue is not None:
                queue.close(cancel=True)  # the running job ends; no result reaches a sink
            sinks.abort()
            raise
        finally:
            self._queue = self._prepare = None
            if queue is not None:
                queue.close()
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        span = (last - first) * 1e-9 if first is not None and last is not None else 0.0
        return RunReport(
            frames=self.counts["frames"],
            first_stamp_ns=first,
            last_stamp_ns=last,
            log_duration_s=span if log_duration_s is None else float(log_duration_s),
            wall_s=wall,
            cpu_s=cpu,
            timings_s=dict(self.timings_s),
            counts=self.counts
            | dict(
                target_points=len(self.target_cloud),
                scene_points=len(self.scene),
                anchors=int(self.hilbert.num_anchors),
            ),
            source_exhausted=exhausted,
        )

    def _timed(self, call: Callable[[FrameResult], None], result: FrameResult) -> None:
        t0 = time.perf_counter()
        call(result)
        self.timings_s["sinks"] = self.timings_s.get("sinks", 0.0) + time.perf_counter() - t0
