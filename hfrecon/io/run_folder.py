"""The run folder: where a `hfrecon process` run writes, what the files are called, and the
summary that describes the run. A default folder is always new, so a run never overwrites."""

from __future__ import annotations

import datetime as _dt
import platform
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path

from hfrecon.errors import OutputError
from hfrecon.io.atomic import write_json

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
        return self._p(".fused.npz")

    @property
    def ply(self) -> Path:
        return self._p(".fused.ply")

    @property
    def summary(self) -> Path:
        return self._p(".summary.json")

    @property
    def config(self) -> Path:
        return self._p(".config.toml")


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
    paths: RunPaths, *, log: Path, cfg, report, sink_timings: dict, outputs, setup_s: float = 0.0
) -> dict:
    """Write `<stem>.summary.json` (atomically) and return what it holds."""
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
        "setup_s": round(setup_s, 6),
        "wall_s": round(report.wall_s, 6),
        "real_time_factor": round(report.real_time_factor, 4),  # log duration / wall_s
        "cpu_s": round(report.cpu_s, 6),
        "cpu_real_time_factor": round(report.cpu_real_time_factor, 4),  # log duration / cpu_s
        "outputs": {k: str(v) for k, v in outputs.items()},
        "versions": versions(),
    }
    write_json(paths.summary, summary)
    return summary
