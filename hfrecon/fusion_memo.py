"""Issue 18: the fusion rule re-evaluated only at the cells whose inputs changed since the last
output frame. The rules of `hfrecon.fusion` are per cell (every output cell is a function of
the experts' values at that cell and the rule's parameters, computed by numpy's element-wise
operations, which give a cell the same bits whether it is computed in a whole array or in a
subset), so a cell whose every expert value is the same bits as last time gets the same fused
value: it is copied, the others are computed. Most cells of the target box do not change
between two output frames (between prior runs 80-95 % on the side pass).

One memo per target mask (the workspace's cached array: one pipeline's, for as long as its grid
keeps its shape), held by a weak reference, so a finished run's memo goes with its mask."""

from __future__ import annotations

import weakref
from collections.abc import Callable
from functools import partial

import numpy as np

Rule = Callable[[dict[str, np.ndarray]], np.ndarray]
_MEMOS: dict[int, tuple[weakref.ref, tuple, dict[str, np.ndarray], np.ndarray]] = {}


def rule_key(rule: Rule, elementwise: tuple) -> tuple | None:
    """What identifies `rule` and its parameters; None when it is not known to be per cell."""
    if isinstance(rule, partial) and rule.func in elementwise:
        kw = tuple(sorted(rule.keywords.items()))
        if all(isinstance(v, int | float | bool | str) for _, v in kw) and not rule.args:
            return (rule.func, kw)
        return None
    return (rule,) if rule in elementwise else None


def apply(
    rule: Rule, present: dict[str, np.ndarray], owner: np.ndarray, elementwise: tuple
) -> np.ndarray:
    """rule(present), reusing the last result for `owner` (the target mask) at the cells where
    every array of `present` has the same bits as then (same names, dtypes and lengths)."""
    key = rule_key(rule, elementwise)
    if key is None or not present:
        return rule(present)
    names = tuple(sorted(present))
    last = _MEMOS.get(id(owner))
    changed = None
    if last is not None and last[0]() is owner and last[1] == (key, names):
        old = last[2]
        if all(_comparable(present[n], old[n]) for n in names):
            changed = np.zeros(len(last[3]), bool)
            for n in names:
                changed |= _differs(present[n], old[n])
    if changed is None:
        out = np.asarray(rule(present))
    else:
        out = last[3].copy()  # pyright: ignore[reportOptionalSubscript]
        if changed.any():
            out[changed] = rule({n: v[changed] for n, v in present.items()})
    if out.ndim == 1 and len(out) == len(next(iter(present.values()))):
        ref = weakref.ref(owner, lambda _, k=id(owner): _MEMOS.pop(k, None))
        _MEMOS[id(owner)] = (ref, (key, names), dict(present), out)
    return out.copy()


def _comparable(a: np.ndarray, b: np.ndarray) -> bool:
    return a.ndim == 1 and a.shape == b.shape and a.dtype == b.dtype


def _differs(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Per cell: not the same bits (0.0 and -0.0 differ; a NaN is the same as its own bits)."""
    if a.dtype.kind in "fiub" and a.dtype.itemsize in (1, 2, 4, 8):
        bits = np.dtype(f"u{a.dtype.itemsize}")
        return a.view(bits) != b.view(bits)
    return a != b
