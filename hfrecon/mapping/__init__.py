"""Occupancy mapping: the online Hilbert map (seed 3.1) and the OctoMap baseline."""

from hfrecon.mapping.hilbert import HilbertMap, Params, UpdateStats

__all__ = ["HilbertMap", "Params", "UpdateStats"]
