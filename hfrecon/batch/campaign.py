"""A campaign: the runs `hfrecon batch` does, read from a folder of logs or a TOML campaign file.

A campaign file (paths relative to the file's folder):

    [campaign]
    logs = "../work/suite-dev"          # the runs' logs are relative to this folder
    pipelines = ["default.toml"]        # for every run, before the log's target preset
    set = ["output.rerun=false"]        # for every run, after every pipeline file
    octomap = true                      # also score the OctoMap baseline
    plots = false                       # write the evaluation's PNG plots

    [presets]                           # optional: every run once per preset, named <run>-<preset>
    default = []
    seed = ["seed.toml"]

    [[run]]
    log = "fighter-port.mcap"           # required
    name = "fighter-port"               # default: the log's stem
    group = "default"                   # what the campaign's mean/worst are taken over
    pipelines = []                      # after the target preset
    set = []
    presets = ["default"]               # a subset of [presets]
    octomap = true                      # this run's choice (over the campaign's)
    target = "x.target.toml"            # default: <stem>.target.toml beside the log, if there
    truth = "x.truth.npz"               # default: <stem>.truth.npz beside the log, if there
    simulate = { mesh = "...", ... }    # how scripts/make_suite.py makes the log (not read here)

A run's config: defaults <- campaign pipelines <- extra pipelines (CLI) <- the target preset <-
the run's pipelines <- its preset's pipelines <- campaign set <- run set <- extra set (CLI)."""

from __future__ import annotations

import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from hfrecon.errors import ConfigError, InputError

DEFAULT_GROUP = "default"
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.+-]*$")


class _Settings(BaseModel):
    model_config = ConfigDict(extra="forbid")

    logs: str = Field(default=".", description="Folder the runs' logs are relative to.")
    pipelines: list[str] = Field(default_factory=list)
    set: list[str] = Field(default_factory=list)
    octomap: bool = False
    plots: bool = True


class _Run(BaseModel):
    model_config = ConfigDict(extra="forbid")

    log: str
    name: str | None = None
    group: str | None = None
    pipelines: list[str] = Field(default_factory=list)
    set: list[str] = Field(default_factory=list)
    presets: list[str] | None = None
    octomap: bool | None = None
    target: str | None = None
    truth: str | None = None
    simulate: dict[str, Any] = Field(default_factory=dict)


class _CampaignFile(BaseModel):
    model_config = ConfigDict(extra="forbid")

    campaign: _Settings = Field(default_factory=_Settings)
    presets: dict[str, list[str]] = Field(default_factory=dict)
    run: list[_Run] = Field(default_factory=list)


@dataclass(frozen=True)
class RunSpec:
    """One run of a campaign: its log, ground truth and how its config is built."""

    name: str
    log: Path
    truth: Path | None
    pipelines: tuple[Path, ...]
    overrides: tuple[str, ...]
    group: str = DEFAULT_GROUP
    octomap: bool = False
    plots: bool = True

    def config(self):
        """The run's PipelineConfig (ConfigError when a pipeline file or override is bad)."""
        from hfrecon.config import load_config

        return load_config(list(self.pipelines), list(self.overrides))


@dataclass(frozen=True)
class Campaign:
    """The runs of a campaign and where it was read from."""

    source: Path
    runs: tuple[RunSpec, ...]
    settings: dict[str, Any] = field(default_factory=dict)


def _resolve(base: Path, value: str) -> Path:
    # absolute but not through symlinks: a linked log keeps its own name
    return Path(os.path.abspath(base / os.path.expandvars(os.path.expanduser(value))))


def _first(*values):
    return next(v for v in values if v is not None)


def _beside(log: Path, suffix: str) -> Path | None:
    stem = log.name[: -len(log.suffix)] if log.suffix else log.name
    path = log.with_name(stem + suffix)
    return path if path.is_file() else None


def _check_name(name: str, where: str) -> str:
    if not _NAME.match(name):
        raise ConfigError(f"{where}: run name {name!r} is not a plain file name")
    return name


def load_campaign(
    path: Path,
    *,
    pipelines: list[Path] | None = None,
    overrides: list[str] | None = None,
    logs_root: Path | None = None,
    octomap: bool | None = None,
    plots: bool | None = None,
) -> Campaign:
    """Read a campaign file or a folder of logs. `pipelines` and `overrides` are added to every
    run (after the campaign's own); `logs_root` replaces the campaign's `logs` folder."""
    path = Path(path)
    if path.is_dir():
        return _from_folder(path, pipelines or [], overrides or [], octomap, plots)
    if not path.is_file():
        raise InputError(f"{path}: no such campaign file or folder")
    from hfrecon.config import read_toml

    try:
        data = _CampaignFile.model_validate(read_toml(path))
    except ValidationError as e:
        first = e.errors()[0]
        where = ".".join(str(p) for p in first["loc"])
        raise ConfigError(f"{path}: {where}: {first['msg']}") from None
    base = path.parent.resolve()
    s = data.campaign
    root = Path(os.path.abspath(logs_root)) if logs_root else _resolve(base, s.logs)
    common = [_resolve(base, p) for p in s.pipelines] + [
        Path(os.path.abspath(p)) for p in pipelines or []
    ]
    for name, files in data.presets.items():
        _check_name(name, f"{path}: [presets]")
        data.presets[name] = [str(_resolve(base, p)) for p in files]
    runs: list[RunSpec] = []
    for i, r in enumerate(data.run):
        where = f"{path}: run {i + 1} ({r.log})"
        log = _resolve(root, r.log)
        target = _resolve(root, r.target) if r.target else _beside(log, ".target.toml")
        truth = _resolve(root, r.truth) if r.truth else _beside(log, ".truth.npz")
        name = r.name or (log.name[: -len(log.suffix)] if log.suffix else log.name)
        chosen = r.presets if r.presets is not None else list(data.presets)
        for p in chosen:
            if p not in data.presets:
                raise ConfigError(f"{where}: no preset {p!r} in [presets]")
        head = common + ([target] if target else []) + [_resolve(base, p) for p in r.pipelines]
        sets = tuple(s.set) + tuple(r.set) + tuple(overrides or [])
        for preset in chosen or [None]:
            extra = [Path(p) for p in data.presets[preset]] if preset else []
            runs.append(
                RunSpec(
                    name=_check_name(f"{name}-{preset}" if preset else name, where),
                    log=log,
                    truth=truth,
                    pipelines=tuple(head + extra),
                    overrides=sets,
                    group=r.group or preset or DEFAULT_GROUP,
                    octomap=_first(octomap, r.octomap, s.octomap),
                    plots=s.plots if plots is None else plots,
                )
            )
    _unique(runs, path)
    return Campaign(path.resolve(), tuple(runs), {"logs": str(root)})


def _from_folder(folder: Path, pipelines, overrides, octomap, plots) -> Campaign:
    """Every `*.mcap` in `folder` (sorted), each with its target preset and truth if beside it."""
    logs = sorted(p for p in folder.glob("*.mcap") if p.is_file())
    if not logs:
        raise InputError(f"{folder}: no logs (*.mcap) in this folder")
    runs = []
    for log in logs:
        log = Path(os.path.abspath(log))
        target = _beside(log, ".target.toml")
        runs.append(
            RunSpec(
                name=_check_name(log.stem, str(folder)),
                log=log,
                truth=_beside(log, ".truth.npz"),
                pipelines=tuple(
                    [Path(p).resolve() for p in pipelines] + ([target] if target else [])
                ),
                overrides=tuple(overrides),
                octomap=bool(octomap),
                plots=True if plots is None else plots,
            )
        )
    root = os.path.abspath(folder)
    return Campaign(Path(root), tuple(runs), {"logs": root})


def _unique(runs: list[RunSpec], path: Path) -> None:
    seen: set[str] = set()
    for r in runs:
        if r.name in seen:
            raise ConfigError(f"{path}: two runs are named {r.name!r}; give one a `name`")
        seen.add(r.name)


def select(campaign: Campaign, patterns: list[str]) -> Campaign:
    """Only the runs whose name matches one of the shell patterns (`side_pass*`)."""
    from dataclasses import replace
    from fnmatch import fnmatchcase

    runs = tuple(r for r in campaign.runs if any(fnmatchcase(r.name, p) for p in patterns))
    if not runs:
        raise ConfigError(f"--only {','.join(patterns)}: no run of {campaign.source} matches")
    return replace(campaign, runs=runs)
