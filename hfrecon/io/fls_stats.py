"""The FLS front end's counts (issue 19): what it kept and suppressed over a run's pings, for
summary.json (`input.source.fls`) and process's table (row "FLS front end")."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any


@dataclass
class FrontEndStats:
    """Counts over the pings seen."""

    pings: int = 0
    returns: int = 0  # returns kept (each one elevation arc)
    empty_pings: int = 0  # pings with no return at all
    no_return_beams: int = 0  # usable beams without a return, summed over pings
    free_rays: int = 0  # free-only rays those beams gave ([sonar] free_no_return)
    ghosts: int = 0  # later returns dropped as multipath (at twice a kept return's range)
    weak_secondary: int = 0  # later returns dropped: too close behind or too weak
    near_field_beams: int = 0  # beams whose near field held a pixel above the detection floor
    bad_beams: int = 0  # beams dropped for a non-finite or zero direction
    apertures: set[float] = field(default_factory=set)  # apertures used, deg (rounded)

    def record(self) -> dict[str, Any]:
        """The counts as summary.json holds them (apertures a sorted list)."""
        out: dict[str, Any] = {k: v for k, v in vars(self).items() if k != "apertures"}
        out["apertures_deg"] = sorted(self.apertures)
        return out


def source_record(source) -> dict[str, Any]:
    """`{"fls": counts}` for a frame source that read FLS images; {} otherwise."""
    fls = getattr(source, "_fls", None)
    stats = getattr(fls, "stats", None)
    return {"fls": stats.record()} if isinstance(stats, FrontEndStats) else {}


def table_rows(source_summary: dict) -> list[tuple[str, str]]:
    """process's table row for summary.json's `input.source` ([] for point-cloud runs)."""
    c = source_summary.get("fls")
    if not c:
        return []
    aperture = ", ".join(f"{a:g}" for a in c["apertures_deg"]) or "-"
    line = (
        f"{c['pings']} pings, {c['returns']} returns ({c['empty_pings']} pings empty, "
        f"{c['no_return_beams']} beams without a return, {c['free_rays']} free rays); "
        f"suppressed: {c['ghosts']} multipath, {c['weak_secondary']} weak/close later returns, "
        f"{c['near_field_beams']} near-field beams, {c['bad_beams']} bad beams; "
        f"aperture {aperture} deg"
    )
    return [("FLS front end", line)]
