"""Forward-looking-sonar dive simulator: scene, trajectory, sonar ray casting, ROS 2 MCAP writer and
ground truth. `simulate_dive(mesh_path, params, out)` is what `hfrecon simulate` runs."""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:  # the type checker sees the names that __getattr__ hands out
    from hfrecon.sim.dive import DiveSummary, simulate_dive
    from hfrecon.sim.params import SimParams

__all__ = ["DiveSummary", "SimParams", "simulate_dive"]


def __getattr__(name: str):
    # lazy, so `hfrecon --help` (which imports sim.params) stays light
    if name in ("DiveSummary", "simulate_dive"):
        from hfrecon.sim import dive

        return getattr(dive, name)
    if name == "SimParams":
        from hfrecon.sim.params import SimParams

        return SimParams
    raise AttributeError(name)
