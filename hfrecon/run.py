"""One reconstruction run as a library call: `reconstruct(log, cfg, out)` reads the log frame by
frame, writes every output into one run folder and returns what the summary holds. The CLI's
`process` command, the benchmarks and the tests all go through here, so a run is the same run
whoever starts it. Nothing is written before the log, the config and the prior have been
checked; a run that does not finish leaves nothing under a final name."""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from hfrecon.config import PipelineConfig
from hfrecon.errors import InputError, OutputError
from hfrecon.types import CountedSource, FrameResult

if TYPE_CHECKING:
    from hfrecon.pipeline_parts import RunReport

log_ = logging.getLogger(__name__)


@dataclass(frozen=True)
class RunSummary:
    """What a finished run wrote: its folder, the file stem, the summary.json content and the
    outputs by kind (npz, ply, config, rrd, mcap, summary)."""

    folder: Path
    stem: str
    summary: dict
    outputs: dict[str, Path]


@dataclass(frozen=True)
class RunStart:
    """Handed to `on_start` once the set-up is done and the first frame is about to be read."""

    start_ns: int  # first log time of the file
    duration_s: float  # the log's span: what a progress bar runs over
    setup_s: float  # reading the log's index, loading the prior (the imports not included)
    folder: Path
    imports_s: float = 0.0  # the run's first imports of its modules (torch, numba, the SDKs)


def reconstruct(
    log: Path,
    cfg: PipelineConfig,
    out: Path | None = None,
    *,
    force: bool = False,
    on_frame: Callable[[FrameResult], None] | None = None,
    on_start: Callable[[RunStart], None] | None = None,
    detect_target: bool = False,
    refine_target: bool = False,
) -> RunSummary:
    """Reconstruct the target of `log` with `cfg` into `out` (default: a new runs/<stem>-<time>
    folder; an existing non-empty `out` only with `force`). `on_frame` sees every frame's result,
    `on_start` the end of the set-up. A config without a target takes `<log>.target.toml` from
    beside the log (the summary says which file); with `detect_target`, a run with neither finds
    the target in the log's points (the summary's target.detected); with `refine_target`, a
    given box is detected again near where it is (target.detected.moved says how far it moved).
    Errors are HfreconErrors."""
    from hfrecon.atomic import interrupts_remove_partials
    from hfrecon.io.mcap_source import FrameSource
    from hfrecon.io.run_folder import RunPaths, make_run_folder
    from hfrecon.pipeline import ReconPipeline

    t0 = time.perf_counter()
    log = Path(log)
    if not log.exists():
        raise InputError(f"{log}: no such file")
    imports_s = _import_modules(cfg)  # the set-up's seconds do not count them
    t0 += imports_s
    with _numpy_warnings_counted() as numeric:  # from the set-up on
        _check_out(out)
        source = FrameSource.from_config(log, cfg.input, cfg.sonar)  # a bad log: said first
        cfg, target_file, detected = _target_for(log, cfg, detect_target, refine_target)
        stem = cfg.output.name or _log_stem(log)
        pipe = ReconPipeline.from_config(cfg)  # checks the memory budget, loads the prior
        created = out is None or not Path(out).exists()
        paths = RunPaths(make_run_folder(out, stem, force=force), stem)
        before = _final_files(paths)
        try:
            with interrupts_remove_partials():
                summary = _run(
                    log, cfg, paths, pipe, source, (t0, imports_s), (target_file, detected),
                    on_frame, on_start, numeric,
                )  # fmt: skip
        except BaseException:
            _remove_unfinished(paths, before, created)
            raise
    outputs = {k: Path(v) for k, v in summary["outputs"].items()} | {"summary": paths.summary}
    return RunSummary(folder=paths.folder, stem=stem, summary=summary, outputs=outputs)


def _import_modules(cfg: PipelineConfig) -> float:
    """Import the run's modules (the pipeline, numba, torch for the prior and the output workers,
    the viewers' SDKs); the seconds that took (a process's first run pays them; `setup_s` is the
    rest). Ctrl-C in an import is raised after it (a half imported torch aborted a run)."""
    import importlib

    from hfrecon import jit_signals

    t0 = time.perf_counter()
    names = ["hfrecon.atomic", "hfrecon.io.mcap_source", "hfrecon.io.run_folder"]
    names += ["hfrecon.io.sinks", "hfrecon.pipeline", "numba", "hfrecon.mapping"]
    if "prior" in cfg.fusion.experts:
        names += ["hfrecon.prior.shape_prior", "hfrecon.prior.gate"]
        names += ["hfrecon.target_detect.detector"]
    names += ["torch"] if cfg.output.threads else []  # OutputQueue sets its workers' threads
    names += ["hfrecon.io.rerun_sink"] if cfg.output.rerun else []
    names += ["hfrecon.io.mcap_sink"] if cfg.output.mcap else []
    with jit_signals.deferred():
        for name in names:
            importlib.import_module(name)
    return time.perf_counter() - t0


def _run(log, cfg, paths, pipe, source, t0, target, on_frame, on_start, numeric) -> dict:
    """The run's outline: sinks, the frame loop, then config and summary (last, so a folder with
    a summary is a finished run). `t0` is (the set-up's start, the imports' seconds)."""
    target_file, detected = target
    t0, imports_s = t0
    from hfrecon.atomic import write_text
    from hfrecon.config import to_toml
    from hfrecon.io.run_folder import write_summary
    from hfrecon.prior_runs import gate_record

    # the source's frame (input.fixed_frame, else the TF tree's root; input.source.fixed_frame)
    sinks = _sinks(cfg, paths, pipe, world_frame=lambda: source.stats.fixed_frame or "map")
    setup_s = time.perf_counter() - t0
    if on_start is not None:
        on_start(RunStart(source.start_ns, source.duration_s, setup_s, paths.folder, imports_s))
    report = pipe.run(
        source,
        sinks,
        max_frames=cfg.max_frames,
        on_frame=on_frame,
        log_duration_s=source.duration_s if cfg.max_frames is None else None,
    )
    warnings = _source_warnings(source, report, log.name)
    for line in numeric():
        log_.warning("%s", line)
        warnings.append(line)
    write_text(paths.config, to_toml(cfg))
    outputs = paths.outputs(rerun=cfg.output.rerun, mcap=cfg.output.mcap)
    outputs = {name: path for name, path in outputs.items() if path.exists()}
    summary = write_summary(
        paths,
        log=log,
        cfg=cfg,
        report=report,
        sink_timings=sinks.timings_s,
        outputs=outputs,
        setup_s=setup_s,
        imports_s=imports_s,
        target_file=target_file,
        target_detected=detected,
        warnings=warnings,
        prior_gate=gate_record(pipe),
    )
    return summary


def target_beside(log: Path, cfg: PipelineConfig) -> tuple[PipelineConfig, Path | None]:
    """`cfg` with a target box: its own, or, when it gives none, the `[target]` table of
    `<log>.target.toml` beside the log (which `hfrecon simulate` writes); that file then states
    the whole target (box, pose, mirror plane), over the config's other target values."""
    from pydantic import ValidationError

    from hfrecon.config import TargetConfig, read_toml
    from hfrecon.errors import ConfigError

    t = cfg.target
    if t.given:
        return cfg, None
    if t.center is not None or t.size is not None:
        given, missing = ("center", "size") if t.center is not None else ("size", "center")
        raise ConfigError(
            f"target.{given} is given but target.{missing} is not: give both, or neither to "
            f"use {Path(log).with_suffix('.target.toml').name} beside the log"
        )
    path = Path(log).with_suffix(".target.toml")
    if not path.is_file():
        raise ConfigError(
            f"no target box for {Path(log).name}: pass --pipeline {path.name} or "
            "--set target.center=[X,Y,Z] --set target.size=[LX,LY,LZ] (metres, world frame), "
            f"write {path.name} with `hfrecon target {Path(log).name}`, or pass --detect-target"
        )
    data = read_toml(path)
    if set(data) != {"target"} or not isinstance(data["target"], dict):
        raise ConfigError(f"{path}: a target file holds one [target] table and nothing else")
    try:
        target = TargetConfig.model_validate(t.model_dump() | data["target"])
    except ValidationError as e:  # the first problem, on one line
        first = e.errors()[0]
        where = ".".join(str(p) for p in first["loc"])
        raise ConfigError(f"{path}: target.{where}: {first['msg']}") from None
    if not target.given:
        raise ConfigError(f"{path}: the [target] table needs center and size")
    return cfg.model_copy(update={"target": target}), path


def _target_for(log: Path, cfg: PipelineConfig, detect: bool, refine: bool = False):
    """(cfg with its target box, the target file it came from, the detection record): with
    `detect` and neither a box in `cfg` nor a target file beside the log, the box found in the
    log's measured points (nose/tail by the prior when it is fused); with `refine`, the given
    box detected again around where it is, with how far it moved."""
    given = cfg.target.given or Path(log).with_suffix(".target.toml").is_file()
    if refine and given:
        return _refined(log, cfg)
    if not detect or given:
        return (*target_beside(log, cfg), None)
    if cfg.target.center is not None or cfg.target.size is not None:
        return (*target_beside(log, cfg), None)  # says what is missing
    from hfrecon.target_detect import detect_in_log
    from hfrecon.target_detect.target_file import detection_record

    det = detect_in_log(log, cfg)
    if "prior" in cfg.fusion.experts:
        from hfrecon.target_detect.nose_tail import resolve_with_prior

        det = resolve_with_prior(det, cfg)
    return _with_box(cfg, det), None, detection_record(det)


def _with_box(cfg: PipelineConfig, det) -> PipelineConfig:
    """`cfg` with the detected box as its target (mirror plane: the target's y = 0)."""
    from hfrecon.config import TargetConfig

    found = {"center": det.center, "rpy_deg": det.rpy_deg, "size": det.size}
    found |= {"symmetry_normal": (0.0, 1.0, 0.0), "symmetry_offset": 0.0}
    target = TargetConfig.model_validate(cfg.target.model_dump() | found)
    return cfg.model_copy(update={"target": target})


def _refined(log: Path, cfg: PipelineConfig):
    """`--refine-target`: the given box (config or target file) detected again near itself."""
    from hfrecon.target_detect import detect_in_log
    from hfrecon.target_detect.refine import keep_nose, moved, search_circle
    from hfrecon.target_detect.target_file import detection_record

    cfg, target_file = target_beside(log, cfg)
    t = cfg.target
    assert t.center is not None and t.size is not None  # target_beside gives a whole box
    near, radius = search_circle(t.center, t.size, cfg.detect.refine_radius)
    det = keep_nose(detect_in_log(log, cfg, near=near, radius=radius), t.rpy_deg)
    given = {"center": list(t.center), "rpy_deg": list(t.rpy_deg), "size": list(t.size)}
    record = detection_record(det) | {"refined_from": given, "moved": moved(given, det)}
    return _with_box(cfg, det), target_file, record


@contextlib.contextmanager
def _numpy_warnings_counted():
    """RuntimeWarnings (numpy's 'invalid value', 'overflow', ...) become counted lines of the
    summary (the yielded function lists them) instead of raw stderr text; other warnings are
    shown as usual afterwards."""
    import threading
    import warnings

    if threading.current_thread() is not threading.main_thread():
        # the warning filters are process-wide: runs in threads leave them to their caller
        yield list
        return
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")

        def lines() -> list[str]:
            counts: dict[str, int] = {}
            for w in caught:
                if issubclass(w.category, RuntimeWarning):
                    key = f"{w.message} ({Path(w.filename).name}:{w.lineno})"
                    counts[key] = counts.get(key, 0) + 1
            return [f"{n} numeric warning(s): {what}" for what, n in sorted(counts.items())]

        yield lines
    others = {  # once per place, as Python's default filter would show them
        (str(w.message), w.category, w.filename, w.lineno): w
        for w in caught
        if not issubclass(w.category, RuntimeWarning)
    }
    for w in others.values():
        warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)


def _source_warnings(source: CountedSource, report: RunReport, name: str) -> list[str]:
    """The source's warning lines. A run cut short by max_frames leaves the source's generator
    before its own summing-up, so the counts are summarised and logged here."""
    from hfrecon.io.fls_stats import source_record

    stats = source.stats
    if not report.source_exhausted:
        stats.summarise()
        for w in stats.warnings:
            log_.warning("%s: %s", name, w)
    report.source_stats = dataclasses.asdict(stats) | source_record(source)  # FLS: its counts
    return list(stats.warnings)


def _sinks(cfg, paths, pipe, *, world_frame: Callable[[], str]):
    """The configured sinks as one CompositeSink (viewer sinks import their SDKs lazily)."""
    from hfrecon.final_mesh import for_files
    from hfrecon.io.sinks import CompositeSink, GridFileSink

    sinks = {}
    try:
        if cfg.output.rerun:
            from hfrecon.io.rerun_sink import RerunSink

            sinks["rerun"] = RerunSink(
                paths.rrd,
                pipe.target,
                resolution=cfg.workspace.resolution,
                display_threshold=cfg.output.display_threshold,
                name=paths.stem,
            )
        if cfg.output.mcap:
            from hfrecon.io.mcap_sink import McapSink

            sinks["mcap"] = McapSink(
                paths.mcap,
                pipe.target,
                display_threshold=cfg.output.display_threshold,
                world_frame=world_frame,
                zstd_level=cfg.output.mcap_zstd_level,
            )
    except BaseException:
        for sink in sinks.values():
            sink.abort()
        raise
    mesher = for_files(pipe)  # its final target mesh made beside the tie order
    sinks["files"] = GridFileSink(
        paths.npz, paths.ply, pipe.workspace, mesher=mesher, scene_ply_path=paths.scene_ply
    )
    return CompositeSink(sinks, behind=cfg.output.sink_thread)


def _log_stem(log: Path) -> str:
    """The log's name as the outputs' stem; a name that is no file stem needs output.name."""
    from hfrecon.config.fields import check_stem

    try:
        return check_stem(log.stem)
    except ValueError as e:
        raise InputError(f"{log}: {e}; name the outputs with --set output.name=...") from None


def _check_out(out: Path | None) -> None:
    """`--out` must be creatable as a folder: no file on the way (checked before any work)."""
    if out is None:
        return
    for p in (Path(out), *Path(out).parents):
        if p.exists():
            if not p.is_dir():
                what = "exists and is not a folder" if p == Path(out) else f"{p} is a file"
                raise OutputError(f"--out {out}: {what}")
            return


def _final_files(paths) -> dict[Path, tuple[int, int]]:
    """(inode, mtime) of the run's final names that exist before it starts (a --force rerun)."""
    found = {}
    for p in _all_names(paths):
        with contextlib.suppress(FileNotFoundError):
            st = p.stat()
            found[p] = (st.st_ino, st.st_mtime_ns)
    return found


def _all_names(paths) -> list[Path]:
    return [paths.rrd, paths.mcap, paths.npz, paths.ply, paths.config, paths.summary]


def _remove_unfinished(paths, before: dict, created: bool) -> None:
    """After a failure: remove every final file this run wrote (an .rrd finished before the grids
    failed to write is not a run), and the folder if this run made it and it is empty now."""
    for p in _all_names(paths):
        try:
            st = p.stat()
        except OSError:
            continue
        if before.get(p) != (st.st_ino, st.st_mtime_ns):
            with contextlib.suppress(OSError):
                p.unlink()
    if created:
        with contextlib.suppress(OSError):
            os.rmdir(paths.folder)  # only if empty
