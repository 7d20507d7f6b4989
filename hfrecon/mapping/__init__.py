"""Occupancy mapping: the online Hilbert map (seed 3.1) and the OctoMap baseline."""

from hfrecon import jit_signals
from hfrecon.mapping.hilbert import HilbertMap, Params, UpdateStats

jit_signals.install()  # before any kernel compiles: Ctrl-C waits for numba (see jit_signals)

__all__ = ["HilbertMap", "Params", "UpdateStats"]
