"""Where a run uses one core (issue 18): a timeline of CPU per thread against the wall clock.

`Timeline` samples every thread's CPU seconds (/proc/self/task/*/stat, Linux) every `dt` and
records each pipeline stage's start and end on its thread (`pipeline_parts.Timer` wrapped), so
that a run's wall time splits into spans by how many cores were busy, and each span by the
stage the pipeline's (main) thread was in. scripts/bench_process.py --timeline uses it:

    nice python3 scripts/bench_process.py --presets default --timeline work/timeline.txt
"""

from __future__ import annotations

import os
import threading
import time
from contextlib import contextmanager
from pathlib import Path

TICK = os.sysconf("SC_CLK_TCK")


def _thread_cpu() -> dict[int, float]:
    """CPU seconds (user + system) of every thread of this process, by native id."""
    out: dict[int, float] = {}
    for tid in os.listdir("/proc/self/task"):
        try:
            stat = Path(f"/proc/self/task/{tid}/stat").read_text()
        except OSError:
            continue
        fields = stat.rsplit(")", 1)[1].split()
        out[int(tid)] = (int(fields[11]) + int(fields[12])) / TICK
    return out


class Timeline:
    """Samples threads' CPU and records stages while active (`with timeline.active():`)."""

    def __init__(self, dt: float = 0.02) -> None:
        self.dt = dt
        self.samples: list[tuple[float, dict[int, float]]] = []
        self.stages: list[tuple[int, str, float, float]] = []  # native id, stage, t0, t1
        self.stage_cpu: dict[tuple[str, str], float] = {}  # (thread, stage) -> its CPU s
        self.last: dict[int, float] = {}  # every thread's last CPU seconds seen
        self.names: dict[int, str] = {}
        self._stop = threading.Event()
        self.main = self.sampler = -1

    def _sample(self) -> None:
        self.sampler = threading.get_native_id()
        while not self._stop.is_set():
            self.samples.append((time.perf_counter(), cpu := _thread_cpu()))
            self.last.update(cpu)
            for t in threading.enumerate():
                if t.native_id is not None:
                    self.names.setdefault(t.native_id, t.name)
            time.sleep(self.dt)
        self.samples.append((time.perf_counter(), _thread_cpu()))

    @contextmanager
    def active(self):
        from hfrecon import pipeline_parts

        original = pipeline_parts.Timer.__call__
        stages = self.stages

        @contextmanager
        def call(timer, stage: str):
            t0, c0 = time.perf_counter(), time.thread_time()
            try:
                with original(timer, stage):
                    yield
            finally:
                me = threading.get_native_id()
                stages.append((me, stage, t0, time.perf_counter()))
                key = ("main" if me == self.main else threading.current_thread().name, stage)
                self.stage_cpu[key] = self.stage_cpu.get(key, 0.0) + time.thread_time() - c0

        pipeline_parts.Timer.__call__ = call  # pyright: ignore[reportAttributeAccessIssue]
        self.main = threading.get_native_id()
        sampler = threading.Thread(target=self._sample, name="timeline", daemon=True)
        sampler.start()
        try:
            yield self
        finally:
            self._stop.set()
            sampler.join()
            pipeline_parts.Timer.__call__ = original  # pyright: ignore[reportAttributeAccessIssue]

    def report(self, bucket: float = 0.25) -> str:
        """Per-thread CPU, wall split by cores busy and the main thread's stage, a coarse trace."""
        if len(self.samples) < 2:
            return "timeline: no samples"
        (ta, ca), tb = self.samples[0], self.samples[-1][0]
        me = self.sampler
        lines = [f"timeline: {tb - ta:.2f} s wall, {len(self.samples)} samples"]
        per = {t: self.last[t] - ca.get(t, 0.0) for t in self.last}
        for t, c in sorted(per.items(), key=lambda kv: -kv[1]):
            if c > 0.05 and t != me:
                name = "main" if t == self.main else self.names.get(t, "?")
                lines.append(f"    thread {name:<28} {c:6.2f} CPU s")
        lines.append("stages' own CPU s, by thread")
        for (thread, stage), c in sorted(self.stage_cpu.items(), key=lambda kv: -kv[1]):
            lines.append(f"    {thread:<22} {stage:<22} {c:6.2f}")
        busy: dict[str, list[float]] = {}  # main's stage -> [wall at <1.5 cores, wall, cpu]
        trace = []
        for (t0, c0), (t1, c1) in zip(self.samples, self.samples[1:], strict=False):
            cpu = sum(c1.get(t, 0.0) - c0.get(t, 0.0) for t in c1 if t != me)
            stage = self._stage_at(self.main, 0.5 * (t0 + t1))
            rec = busy.setdefault(stage, [0.0, 0.0, 0.0])
            rec[1] += t1 - t0
            rec[2] += cpu
            trace.append((t0 - ta, t1 - t0, cpu, stage))
        # ticks are 10 ms: cores busy per span are judged over buckets, not single samples
        lines.append("main thread's stage: wall s, CPU s of all threads meanwhile, cores busy")
        for stage, (_, wall, cpu) in sorted(busy.items(), key=lambda kv: -kv[1][1]):
            lines.append(f"    {stage:<22} {wall:6.2f} s  {cpu:6.2f} CPU s  {cpu / wall:4.2f}")
        lines.append(f"trace ({bucket} s buckets: cores busy, main's longest stage)")
        k, row = 0.0, []
        while k < tb - ta:
            inside = [r for r in trace if k <= r[0] < k + bucket]
            if inside:
                w = sum(r[1] for r in inside)
                c = sum(r[2] for r in inside)
                longest: dict[str, float] = {}
                for r in inside:
                    longest[r[3]] = longest.get(r[3], 0.0) + r[1]
                top = max(longest.items(), key=lambda kv: kv[1])[0]
                row.append(f"{k:6.2f} {c / w:4.2f} {'#' * round(10 * c / w):<20} {top}")
            k += bucket
        return "\n".join(lines + row + self.spans(ta))

    def spans(self, t0: float, min_s: float = 0.03) -> list[str]:
        """Every thread's stages in time order (start, end, wall s; a stage's adjacent spans
        merged): what each worker ran while the frame loop went on and after it (the tail)."""
        names = dict(self.names) | {self.main: "main"}
        by: dict[str, list[list]] = {}
        for tid, stage, a, b in sorted(self.stages, key=lambda s: s[2]):
            rows = by.setdefault(names.get(tid, str(tid)), [])
            if rows and rows[-1][2] == stage and a - rows[-1][1] < 0.05:
                rows[-1][1] = max(rows[-1][1], b)
            else:
                rows.append([a, b, stage])
        out = ["stages by thread (s from the start: start end wall)"]
        for name, rows in by.items():
            out.append(f"  {name}")
            out += [f"    {a - t0:7.2f} {b - t0:7.2f} {b - a:6.2f} {st}" for a, b, st in rows
                    if b - a >= min_s]  # fmt: skip
        return out

    def _stage_at(self, tid: int, t: float) -> str:
        found = [s for s in self.stages if s[0] == tid and s[2] <= t < s[3]]
        return min(found, key=lambda s: s[3] - s[2])[1] if found else "untimed"
