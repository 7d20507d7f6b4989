"""The run folder, both ways: where a `hfrecon process` run writes and what the files are called
(`RunPaths`), the summary that describes the run, and how a reader finds a run's files again
(`RunPaths.find`, `read_summary`, `default_truth_path`, `run_folders`). A default folder is always
new, so a run never overwrites."""

from __future__ import annotations

import datetime as _dt
import json
import platform
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

from hfrecon.atomic import write_json
from hfrecon.errors import InputError, OutputError

VERSIONED = (
    "hfrecon",
    "numpy",
    "scipy",
    "torch",
    "torchdiffeq",
    "rerun-sdk",
    "foxglove-sdk",
    "mcap",
    "open3d",
    "scikit-image",
    "pydantic",
)


@dataclass(frozen=True)
class RunPaths:
    """Every output of one run, all inside `folder`."""

    folder: Path
    stem: str

    def __post_init__(self) -> None:
        # defense in depth (the config validates output.name too): every file stays in `folder`
        s = self.stem
        if not s or "/" in s or "\\" in s or ".." in s or s.startswith(".") or "\0" in s:
            raise OutputError(f"output name {s!r}: must be a plain file name (no path, no '..')")

    @classmethod
    def find(cls, folder: Path) -> RunPaths:
        """The run in an existing run folder: the stem of its single `<stem>.fused.npz`."""
        folder = Path(folder)
        if not folder.is_dir():
            raise InputError(
                f"{folder}: not a run folder (expected a folder from `hfrecon process`)"
            )
        found = sorted(p.name.removesuffix(NPZ_SUFFIX) for p in folder.glob("*" + NPZ_SUFFIX))
        if not found:
            raise InputError(f"{folder}: no <stem>{NPZ_SUFFIX} here; run `hfrecon process` first")
        if len(found) > 1:
            raise InputError(f"{folder}: several runs ({', '.join(found)}); keep one per folder")
        return cls(folder, found[0])

    def _p(self, suffix: str) -> Path:
        return self.folder / f"{self.stem}{suffix}"

    @property
    def rrd(self) -> Path:
        return self._p(".rrd")

    @property
    def mcap(self) -> Path:
        return self._p(".mcap")

    @property
    def npz(self) -> Path:
        return self._p(NPZ_SUFFIX)

    @property
    def ply(self) -> Path:
        """The target's mesh (inside the target box + margin)."""
        return self._p(".fused.ply")

    @property
    def scene_ply(self) -> Path:
        """The scene's mesh around the target (the target cut out)."""
        return self._p(".scene.ply")

    @property
    def summary(self) -> Path:
        return self._p(".summary.json")

    @property
    def config(self) -> Path:
        return self._p(".config.toml")

    def outputs(self, *, rerun: bool, mcap: bool) -> dict[str, Path]:
        """The files a `process` run writes, by kind (what summary.json's `outputs` lists)."""
        out = {"npz": self.npz, "ply": self.ply, "scene_ply": self.scene_ply, "config": self.config}
        if rerun:
            out["rrd"] = self.rrd
        if mcap:
            out["mcap"] = self.mcap
        return out

    def eval_file(self, kind: str) -> Path:
        """What `evaluate` writes: kind "eval.json", "eval.md", "roc.png", ..."""
        return self._p(f".{kind}")


NPZ_SUFFIX = ".fused.npz"


def read_summary(paths: RunPaths) -> dict[str, Any]:
    """The run's summary.json ({} when the run has none); unreadable JSON is an InputError."""
    if not paths.summary.exists():
        return {}
    try:
        summary = json.loads(paths.summary.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise InputError(f"{paths.summary}: not valid JSON ({e})") from None
    except OSError as e:
        raise InputError(f"{paths.summary}: cannot read ({e.strerror})") from None
    if not isinstance(summary, dict):
        raise InputError(f"{paths.summary}: not a run summary (expected a JSON object)")
    return summary


def logged_input(summary: dict[str, Any]) -> Path | None:
    """The input log a summary names, if any."""
    log = (summary.get("input") or {}).get("log") if isinstance(summary, dict) else None
    return Path(log) if log else None


def default_truth_path(paths: RunPaths, summary: dict[str, Any]) -> Path:
    """`<log stem>.truth.npz` beside the log named in the run's summary.json."""
    from hfrecon.truth import truth_path_for

    log = logged_input(summary)
    if log is None:
        raise InputError(f"{paths.folder}: summary.json names no input log; pass --truth")
    return truth_path_for(log)


def run_folders(path: Path) -> list[Path]:
    """`path` itself when it is a run folder, else its run sub-folders (sorted)."""
    path = Path(path)
    if not path.is_dir():
        raise InputError(f"{path}: not a folder (expected a run folder from `hfrecon process`)")
    if any(path.glob("*" + NPZ_SUFFIX)):
        return [path]
    runs = sorted({p.parent for p in path.glob("*/*" + NPZ_SUFFIX)})
    if not runs:
        raise InputError(f"{path}: no run folders (<stem>{NPZ_SUFFIX}) here or one level below")
    return runs


def _is_nonempty_dir(path: Path) -> bool:
    return path.is_dir() and any(path.iterdir())


def make_run_folder(out: Path | None, stem: str, *, force: bool = False, now=None) -> Path:
    """Create the run folder: `out` (must be new or empty unless `force`), or by default a new
    `runs/<stem>-<YYYYmmdd-HHMMSS>` (numbered `-2`, `-3`, ... if that exists)."""
    if out is not None:
        out = Path(out)
        if out.exists() and not out.is_dir():
            raise OutputError(f"--out {out}: exists and is not a folder")
        if _is_nonempty_dir(out) and not force:
            raise OutputError(f"--out {out}: folder is not empty; pick a new one or pass --force")
        out.mkdir(parents=True, exist_ok=True)
        return out
    stamp = (now or _dt.datetime.now()).strftime("%Y%m%d-%H%M%S")
    base = Path("runs") / f"{stem}-{stamp}"
    candidate, n = base, 1
    while True:
        try:
            candidate.mkdir(parents=True, exist_ok=False)
            return candidate
        except FileExistsError:
            if not _is_nonempty_dir(candidate):
                return candidate
            n += 1
            candidate = base.with_name(f"{base.name}-{n}")


def versions() -> dict[str, str]:
    """Installed versions of hfrecon and the libraries that shape its numbers."""
    out = {"python": platform.python_version()}
    for name in VERSIONED:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


def write_summary(
    paths: RunPaths,
    *,
    log: Path,
    cfg,
    report,
    sink_timings: dict,
    outputs,
    setup_s: float,
    target_file: Path | None,
    imports_s: float = 0.0,
    warnings: list[str],
    target_detected: dict | None = None,
    prior_gate: dict | None = None,
) -> dict:
    """Write `<stem>.summary.json` (atomically) and return what it holds; `target_file` is the
    `<log>.target.toml` the target box came from (None: the config's own)."""  # fmt: skip
    summary = {
        "input": {
            "log": str(Path(log).resolve()),
            "duration_s": report.log_duration_s,
            "first_stamp_ns": report.first_stamp_ns,
            "last_stamp_ns": report.last_stamp_ns,
            "source": report.source_stats,
        },
        "config": cfg.model_dump(mode="json"),
        "counts": report.counts,
        "timings_s": {k: round(v, 6) for k, v in report.timings_s.items()},
        "sink_timings_s": {k: round(v, 6) for k, v in sink_timings.items()},
        "setup_s": round(setup_s, 6),  # log index, prior load, ... (the imports not included)
        "imports_s": round(imports_s, 6),  # the run's first imports (torch, numba, the SDKs)
        "wall_s": round(report.wall_s, 6),
        "real_time_factor": round(report.real_time_factor, 4),  # log duration / wall_s
        "cpu_s": round(report.cpu_s, 6),
        "cpu_real_time_factor": round(report.cpu_real_time_factor, 4),  # log duration / cpu_s
        "outputs": {k: str(v) for k, v in outputs.items()},
        "versions": versions(),
        "target": {"file": str(target_file) if target_file else None}
        | ({"detected": target_detected} if target_detected is not None else {}),
        "warnings": list(warnings),
    }
    if prior_gate is not None:  # the prior's applicability gate (hfrecon.prior.gate)
        summary["prior_gate"] = prior_gate
    write_json(paths.summary, summary)
    return summary
