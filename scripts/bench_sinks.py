"""Benchmark the output sinks alone (issue 18: "sinks under 1 s a run"), in one process.

The default pipeline runs once on the log into a recorder (no sink work timed); its frame results
are then replayed into fresh sinks (`.rrd`, `.mcap`, grid files) `--repeat` times per mode,
alternating the modes (A B A B), and the best wall / process-CPU seconds of each are printed
with the per-frame (`write`) and final (`finish`) parts:

- `serial`: every sink's `finish` one after the other on the caller's thread, the npz deflated
  member by member (the code before issue 18's second session);
- `beside`: the grid files finished on a thread beside the viewer sinks, the npz members
  deflated on parallel threads (issue 18's second session; `output.sink_thread=false`);
- `behind`: as `beside`, and the viewer sinks (.rrd, .mcap) written and finished on a writer
  thread of their own (today's default, issue 18's third session). The `write` part is then
  the caller's time to queue the frames; `finish` includes waiting for the writer.

Every mode writes the same bytes (checked here for the npz, the PLYs and the .mcap; the .rrd
has a random recording id); `--baseline-code REV` of a revision that wrote the .mcap at another
zstd level (before issue 18's tenth session: zstd 3) gives other .mcap bytes, the same messages.

    nice python3 scripts/bench_sinks.py [--log sample_logs/side_pass.mcap] [--repeat 3]
"""

from __future__ import annotations

import argparse
import hashlib
import io
import sys
import tempfile
import time
import zipfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
MODES = ("serial", "beside", "behind")


class _Recorder:
    """Keeps every frame result (what the sinks would have been handed)."""

    def __init__(self) -> None:
        self.results: list = []
        self.final = None

    def write(self, result) -> None:
        self.results.append(result)

    def finish(self, final) -> None:
        self.final = final

    def abort(self) -> None:
        pass


def _serial_npz(arrays, compresslevel=1) -> bytes:
    """The npz as one zipfile pass (the writer before issue 18's second session)."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED, compresslevel=compresslevel) as zf:
        for name, value in arrays.items():
            with zf.open(f"{name}.npy", "w", force_zip64=True) as f:
                np.lib.format.write_array(f, np.asanyarray(value), allow_pickle=False)
    return buf.getvalue()


def replay(cfg, paths, pipe, rec: _Recorder, mode: str) -> dict:
    """Hand the recorded results to fresh sinks; seconds of the write and finish parts."""
    from hfrecon.io import sinks as sinks_mod
    from hfrecon.run import _sinks

    serial = mode == "serial"
    cfg.output.sink_thread = mode == "behind"
    sinks = _sinks(cfg, paths, pipe, world_frame=lambda: "map")
    files, saved = sinks.sinks["files"], sinks_mod.npz_bytes
    if serial:
        files.finish_beside = False  # pyright: ignore[reportAttributeAccessIssue]
        sinks_mod.npz_bytes = _serial_npz  # pyright: ignore[reportAttributeAccessIssue]
    try:
        w0, c0 = time.perf_counter(), time.process_time()
        for r in rec.results:
            sinks.write(r)
        w1, c1 = time.perf_counter(), time.process_time()
        assert rec.final is not None
        sinks.finish(rec.final)
        w2, c2 = time.perf_counter(), time.process_time()
    finally:
        sinks_mod.npz_bytes = saved
    digest = {
        p.name: hashlib.sha256(p.read_bytes()).hexdigest()[:12]
        for p in (paths.npz, paths.ply, paths.scene_ply, paths.mcap)
    }
    return dict(write=(w1 - w0, c1 - c0), finish=(w2 - w1, c2 - c1), sha=digest)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--log", type=Path, default=ROOT / "sample_logs/side_pass.mcap")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--baseline-code", metavar="REV", help="Also `behind` with REV's code.")
    args = ap.parse_args()
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from code_swap import changed_files, swapped

    modes = [(m, None) for m in MODES]
    files = changed_files(args.baseline_code) if args.baseline_code else []
    if args.baseline_code:
        modes.insert(2, ("behind", args.baseline_code))
        print(f"`behind [code {args.baseline_code}]` swaps {', '.join(files) or 'nothing'}")
    from hfrecon.config import load_config
    from hfrecon.io.mcap_source import FrameSource
    from hfrecon.io.run_folder import RunPaths
    from hfrecon.pipeline import ReconPipeline

    cfg = load_config([ROOT / "pipelines/default.toml", args.log.with_suffix(".target.toml")])
    pipe = ReconPipeline.from_config(cfg)
    rec = _Recorder()
    pipe.run(FrameSource.from_config(args.log, cfg.input, cfg.sonar), rec)
    best: dict[str, dict] = {}
    shas: dict[str, set] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(args.repeat):
            for mode, rev in modes:
                label = mode if rev is None else f"{mode} [code {rev}]"
                folder = Path(tmp) / f"{mode}{rev or ''}{k}"
                folder.mkdir()
                with swapped(rev, files):
                    r = replay(cfg, RunPaths(folder, "run"), pipe, rec, mode)
                b = best.setdefault(label, {})
                for part in ("write", "finish"):
                    old = b.get(part, r[part])
                    b[part] = tuple(min(x, y) for x, y in zip(old, r[part], strict=True))
                shas.setdefault(label, set()).add(tuple(sorted(r["sha"].items())))
    print(f"{args.log.name}: {len(rec.results)} frames; best of {args.repeat}, wall / CPU s")
    for mode, b in best.items():
        total = tuple(x + y for x, y in zip(b["write"], b["finish"], strict=True))
        print(
            f"  {mode:22s} write {b['write'][0]:.3f} / {b['write'][1]:.3f}  finish "
            f"{b['finish'][0]:.3f} / {b['finish'][1]:.3f}  total {total[0]:.3f} / {total[1]:.3f}"
        )
    every = set().union(*shas.values())
    print(f"  same npz, ply and mcap bytes in every run of every mode: {len(every) == 1}")
    for s in sorted(every):
        print("   ", dict(s))


if __name__ == "__main__":
    main()
