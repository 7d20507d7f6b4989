"""Tasks side by side on threads (`output.threads`): the prior run's gate beside its model part
(`pipeline_parts.prior_parts`), the final tie order beside the final meshing
(`pipeline_overlap`), the blind cells' two halves (`fusion_blind.split_occupancy`)."""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor


def overlapped(tasks: list[Callable[[], object] | None], *, threads: bool) -> list:
    """Each task's result, in order (None for a None task). With `threads`, every task but the
    last runs on a thread of its own while the caller runs the last: torch and numpy release
    the GIL, so a prior run uses both cores. Each task must own its inputs (its own RNG, no
    shared mutable state), so the results are the same bits in either mode. A worker's torch
    thread count is set to the caller's (OpenMP keeps it per thread). Every task has finished
    before this returns or raises: the caller's own failure, else the first worker's in order."""
    if not threads or sum(t is not None for t in tasks) < 2:
        return [t() if t is not None else None for t in tasks]
    import torch

    n = torch.get_num_threads()

    def pinned(task: Callable[[], object]) -> Callable[[], object]:
        def run() -> object:
            torch.set_num_threads(n)
            return task()

        return run

    *rest, last = tasks
    with ThreadPoolExecutor(max_workers=len(rest), thread_name_prefix="hfrecon-side") as pool:
        futures = [pool.submit(pinned(t)) if t is not None else None for t in rest]
        try:
            mine = last() if last is not None else None
        except BaseException:
            for f in futures:  # Ctrl-C: the workers finish their task, nothing new starts
                if f is not None:
                    f.cancel()
            raise
        return [f.result() if f is not None else None for f in futures] + [mine]
