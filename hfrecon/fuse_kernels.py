"""Issue 18: `fusion.fuse` for the `counts_x_fused` rules (the default) in one numba pass over
the grid, with the output-frame memo of `fusion_memo` built in.

`fusion.fuse` with numpy makes a dozen arrays of the target box's size per call (the Hilbert
map's calibration over the whole grid, the gathers of each expert, the float64 copies, the
clips, the log-odds, the temper, the memo's compares). Here each cell is read once: outside
the target mask the fused value is the calibrated Hilbert map, inside it the rule, with the
same float64 operations in the same order as `fusion`'s numpy code (numba's exp, log and pow
are the C library's, as numpy's float64 loops are without AVX-512; tests/test_fuse_kernels.py
checks the bits against the numpy path). A cell whose inputs have the same bits as at the last
call for its mask gets the last call's value without a computation (the rule is per cell, so a
value is a function of the cell's inputs and the parameters only, which key the memo).

`fuse` answers None for what it does not cover (other rules, a blur, a mirror reach, other
dtypes); `fusion.fuse` then runs its numpy code."""

from __future__ import annotations

import sys
import threading
import weakref
from functools import partial

import numba
import numpy as np

from hfrecon import jit_signals

jit_signals.install()  # before the kernels compile: Ctrl-C waits for numba

_IN = ("hilbert", "mirror", "counts", "prior", "free")  # the kernel's inputs, in its order
_MEMOS: dict[int, tuple] = {}
_LOCK = threading.Lock()  # the memos are used by one call at a time (another computes every cell)
_NO_MEMO = (np.empty(1, np.uint32), np.empty(1, np.float32), np.empty((4, 1), np.uint32))


@numba.njit(cache=True, nogil=True, inline="always")
def _clip(x, lo, hi):  # numpy's clip: min(max(x, lo), hi), a NaN kept
    if x != x:
        return x
    x = x if x > lo else lo
    return x if x < hi else hi


@numba.njit(cache=True, nogil=True, inline="always")
def _maximum(a, b):  # np.maximum: a NaN propagates
    if a != a:
        return a
    if b != b:
        return b
    return a if a >= b else b


@numba.njit(cache=True, nogil=True, inline="always")
def _power(x, e):  # array ** scalar in numpy: its fast exponents first, else pow
    if e == 1.0:
        return x
    if e == -1.0:
        return 1.0 / x
    if e == 0.0:
        return 1.0
    if e == 0.5:
        return np.sqrt(x)
    if e == 2.0:
        return x * x
    return x**e


@numba.njit(cache=True, nogil=True, inline="always")
def _sigmoid_w(q, w, memo, k):  # 1 / (1 + exp(-w logit q)); memo[k]: the last q and its value
    if q != memo[k, 0]:
        memo[k, 0], memo[k, 1] = q, 1.0 / (1.0 + np.exp(-w * np.log(q / (1.0 - q))))
    return memo[k, 1]


@numba.njit(cache=True, nogil=True, inline="always")
def _calibrated(v, w, memo, k):  # expert_calibration.calibrate without a blur, float32
    if w == 1.0 or v == np.float32(0.5):
        return v
    return np.float32(_sigmoid_w(_clip(np.float64(v), 1e-7, 1.0 - 1e-7), w, memo, k))


@numba.njit(cache=True, nogil=True, inline="always")
def _logit(x, memo, k):
    if x != memo[k, 0]:
        memo[k, 0], memo[k, 1] = x, np.log(x / (1.0 - x))
    return memo[k, 1]


@numba.njit(cache=True, nogil=True, inline="always")
def _power_memo(x, e, memo, k):  # x > 0 only: pow(+0) and pow(-0) may differ
    if x != memo[k, 0] or not x > 0:
        memo[k, 0], memo[k, 1] = x, _power(x, e)
    return memo[k, 1]


@numba.njit(cache=True, nogil=True, inline="always")
def _poe_term(v):
    return _clip(np.float64(v), 1e-12, 1.0 - 1e-12)


@numba.njit(cache=True, nogil=True, inline="always")
def _cell(h, m, c, g, e, opt, prm, memo):
    """fusion.counts_x_fused_floor (after unseen_mirror and temper_prior) at one cell. `memo`:
    each exp/log/pow's last argument and value (neighbouring cells often share one: the count
    floor of the cells without a hit or a pass, a clipped P_g, ...), the same bits."""
    h = _calibrated(h, prm[0], memo, 0)
    m = _calibrated(m, prm[1], memo, 1)
    if opt[7] and np.abs(np.float64(h) - 0.5) <= 1e-6 and m > np.float32(0.5):
        if opt[15] and not c > 0:  # counts_x_fused_nohit: no (mirrored) hit in the cell
            m = np.float32(_sigmoid_w(_poe_term(m), prm[11], memo, 8))
        else:
            m = np.float32(_sigmoid_w(_poe_term(m), prm[7], memo, 2))
    gp = np.float64(g)
    if opt[10]:
        gp = _power_memo(_poe_term(g), prm[2], memo, 3)
    f = gp
    if opt[0] > 0:  # poe over the observed experts, in their order
        a = _poe_term(h if opt[1] == 0 else m)
        occ, free = a, 1.0 - a
        if opt[0] > 1:
            b = _poe_term(h if opt[2] == 0 else m)
            occ = occ * b
            free = free * (1.0 - b)
        f = occ / (occ + free)
        if opt[3]:
            f = f * gp
    if not opt[4]:
        return f
    cv = np.float64(c)
    if opt[5]:
        cell = _maximum(prm[4] + prm[5] * np.float64(e), 1e-3)
        cc = _clip(_maximum(cv, cell), 1e-3, 1.0 - 1e-3)
    else:
        cc = _clip(cv, prm[6], 1.0 - 1e-3)
    if opt[0] == 0 and not opt[3]:
        return cc
    lf = _logit(_clip(f, 1e-3, 1.0 - 1e-3), memo, 4)
    if opt[6] == 1 or (opt[6] == 2 and lf > 0):
        lf = lf * (prm[8] + prm[9] * _power_memo(np.float64(e), prm[10], memo, 5))
    z = _logit(cc, memo, 6) + lf
    if z != memo[7, 0]:
        memo[7, 0], memo[7, 1] = z, 1.0 / (1.0 + np.exp(-z))
    return memo[7, 1]


@numba.njit(cache=True, nogil=True)
def fuse_grid(out, inside, h, m, c, g, e, bits, opt, prm, last_h, last_out, last_in, reuse, store):
    """out[j] for every cell j: the calibrated Hilbert value outside `inside`, the rule inside;
    the last call's value where the inputs' bits (`bits`: h, m, c, g, e as uint32) are the
    same (`reuse`); `store`: keep this call's inputs and values for the next one."""
    hb, mb, cb, gb, eb = bits
    memo = np.full((9, 2), np.nan)  # NaN: equal to no argument
    i = -1
    for j in range(out.size):
        if not inside[j]:
            if reuse and hb[j] == last_h[j]:
                out[j] = last_out[j]
                continue
            v = _calibrated(h[j], prm[0], memo, 0)
        else:
            i += 1
            same = reuse and hb[j] == last_h[j]
            same = same and (not opt[11] or mb[j] == last_in[0, i])
            same = same and (not opt[12] or cb[j] == last_in[1, i])
            same = same and (not opt[13] or gb[j] == last_in[2, i])
            same = same and (not opt[14] or eb[j] == last_in[3, i])
            if same:
                out[j] = last_out[j]
                continue
            v = np.float32(_clip(_cell(h[j], m[j], c[j], g[j], e[j], opt, prm, memo), 0.0, 1.0))
            if store:
                last_in[0, i], last_in[1, i] = mb[j], cb[j]
                last_in[2, i], last_in[3, i] = gb[j], eb[j]
        out[j] = v
        if store:
            last_h[j] = hb[j]
            last_out[j] = v


def _plan(grids, rule, experts, prior_weight, free):
    """(the names of the present inputs, opt, prm) of the kernel for `fusion.fuse`'s arguments;
    None when it does not cover them."""
    from hfrecon import expert_calibration

    fusion = sys.modules.get("hfrecon.fusion")  # the caller's module, not imported: no cycle
    if fusion is None:
        return None
    hw = mw = 1.0
    if isinstance(rule, expert_calibration.Calibrated):
        if rule.blur != 0:
            return None
        hw, mw = rule.weights["hilbert"], rule.weights["mirror"]
        rule = rule.rule
    if isinstance(rule, fusion.SpatialRule):
        if rule.mirror_reach > 0 and "mirror" in grids and "hilbert" in grids:
            return None
        rule = rule.rule
    if isinstance(rule, fusion.PriorWeightedFloor):
        rule = rule.for_prior_weight(prior_weight)
    if rule is fusion.counts_x_fused:
        kw = {"count_floor": 0.0}
    elif (
        isinstance(rule, partial)
        and not rule.args
        and rule.func
        in (
            fusion.counts_x_fused_floor,
            fusion.counts_x_fused_nohit,
        )
    ):
        kw = rule.keywords
    else:
        return None
    names = [n for n in experts if n in grids and not (n == "prior" and prior_weight == 0.0)]
    if not names or "hilbert" not in grids:
        return None
    has_free = free is not None and "counts" in names
    floor, free_floor = float(kw["count_floor"]), float(kw.get("free_floor", 0.0))
    mirror_w, temper = float(kw.get("mirror_weight", 1.0)), float(kw.get("free_temper", 1.0))
    power, occupied = float(kw.get("free_temper_power", 1.0)), kw.get("free_temper_occupied")
    observed = [0 if n == "hilbert" else 1 for n in names if n in ("hilbert", "mirror")]
    nohit = kw.get("mirror_weight_nohit") if "counts" in names else None  # unseen_mirror's
    opt = np.zeros(16, np.int64)
    opt[0], opt[1:1 + len(observed)] = len(observed), observed  # fmt: skip
    opt[3], opt[4] = "prior" in names, "counts" in names
    opt[5] = has_free and floor > free_floor
    opt[6] = 0 if not (has_free and temper < 1.0) else (2 if occupied else 1)
    sharpen = mirror_w != 1.0 or (nohit is not None and float(nohit) != 1.0)
    opt[7] = sharpen and "mirror" in names and "hilbert" in names
    opt[15] = nohit is not None
    opt[10] = "prior" in names and prior_weight < 1.0
    used = {"hilbert": True, "mirror": "mirror" in names, "counts": "counts" in names,
            "prior": "prior" in names, "free": bool(opt[5] or opt[6])}  # fmt: skip
    opt[11:15] = [used[n] for n in _IN[1:]]
    prm = np.array([hw, mw, prior_weight, floor, free_floor,
                    floor - free_floor, max(floor, 1e-3), mirror_w, temper, 1.0 - temper,
                    power, 1.0 if nohit is None else float(nohit)], np.float64)  # fmt: skip
    return [n for n in _IN if used[n]], opt, prm


def fuse(grids, mask, rule, experts, prior_weight: float, free) -> np.ndarray | None:
    """`fusion.fuse(grids, mask, rule, experts, prior_weight=..., free=...)`, the same bits, or
    None where the kernel does not cover the rule or the arrays."""
    plan = _plan(grids, rule, experts, prior_weight, free)
    if plan is None:
        return None
    used, opt, prm = plan
    arrays = dict(grids, free=free)
    shape = np.shape(grids["hilbert"])
    flat = {}
    for n in used:
        a = np.asarray(arrays[n])
        if a.dtype != np.float32 or a.shape != shape or a.ndim != 3:
            return None
        flat[n] = np.ascontiguousarray(a).reshape(-1)
    if np.asarray(mask).dtype != bool or np.shape(mask) != shape:
        return None
    inside = np.ascontiguousarray(mask).reshape(-1)
    if inside.size != flat["hilbert"].size:
        return None
    vals = [flat.get(n, flat["hilbert"]) for n in _IN]
    bits = tuple(v.view(np.uint32) for v in vals)
    out = np.empty(shape, np.float32)
    key = (id(mask), shape, tuple(opt), tuple(prm.tolist()))
    held = _LOCK.acquire(blocking=False)  # busy (another pipeline's call): no memo this time
    try:
        memo = _memo(mask, inside) if held else None
        reuse = memo is not None and memo[4] == key
        last_h, last_out, last_in = memo[1:4] if memo is not None else _NO_MEMO
        h, m, c, g, e = vals
        fuse_grid(out.reshape(-1), inside, h, m, c, g, e, bits, opt, prm, last_h, last_out,
                  last_in, reuse, held)  # fmt: skip
        if memo is not None:
            _MEMOS[id(mask)] = memo[:4] + (key,)
    finally:
        if held:
            _LOCK.release()
    return out


def _memo(mask, inside) -> tuple:
    """(ref, last_h, last_out, last_in, key of the call they hold) for `mask`: a new one (key
    None) when there is none or its arrays do not fit. Called with _LOCK held."""
    n_in, size = int(np.count_nonzero(inside)), inside.size
    entry = _MEMOS.get(id(mask))
    if entry is not None and entry[0]() is mask and entry[1].size == size:
        if entry[3].shape[1] == n_in:
            return entry
    ref = weakref.ref(mask, lambda _, k=id(mask): _MEMOS.pop(k, None))
    arrays = (np.empty(size, np.uint32), np.empty(size, np.float32), np.empty((4, n_in), np.uint32))
    _MEMOS[id(mask)] = entry = (ref, *arrays, None)
    return entry
