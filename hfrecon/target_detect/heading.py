"""The heading's axis candidates of a one-sided view, and the choice among them by the prior.

A footprint's minimum-area rectangle gives the heading of a long, narrow target. An aircraft's
planform is a cross (fuselage, wing, tailplane); its minimum-area rectangle can lie diagonal to
both arms (a high wing seen whole, a short fuselage: the rectangle turns by 30-50 degrees). The
arms are lines of the footprint: projected across the right direction, the points pile up in a
few narrow strips. `line_axes` finds those directions: for every yaw, the points' projections
across it are binned, and the concentration (sum of squared bin shares) peaks where an arm lies
along the yaw. The fuselage and the wing give two peaks; which is the heading, and which way the
nose points, is what the prior's likelihood tells (`hfrecon.target_detect.nose_tail`)."""

from __future__ import annotations

import math

import numpy as np

STEP_DEG = 1.0  # yaw step of the line search
SMOOTH_DEG = 2  # the concentration is averaged over +- this many steps
MIN_APART_DEG = 20.0  # two axes closer than this are one


def concentration(xy: np.ndarray, bin_m: float) -> tuple[np.ndarray, np.ndarray]:
    """(yaws (rad) in [-pi/2, pi/2), concentration of the points across each yaw)."""
    yaws = np.radians(np.arange(-90.0, 90.0, STEP_DEG))
    p = np.asarray(xy, float) - np.mean(xy, axis=0)
    out = np.empty(len(yaws))
    for i, a in enumerate(yaws):
        v = p @ np.array([-math.sin(a), math.cos(a)])
        _, counts = np.unique(np.floor(v / bin_m).astype(np.int64), return_counts=True)
        share = counts / len(v)
        out[i] = float(share @ share)
    k = SMOOTH_DEG
    wrapped = np.concatenate([out[-k:], out, out[:k]])
    smooth = np.convolve(wrapped, np.ones(2 * k + 1) / (2 * k + 1), mode="valid")
    return yaws, smooth


def line_axes(xy: np.ndarray, *, bin_m: float, top: int) -> list[float]:
    """Up to `top` yaws (rad, in [-pi/2, pi/2)) of the footprint's arms, strongest first: the
    local maxima of the concentration, at least MIN_APART_DEG apart."""
    if len(xy) < 10:
        return []
    yaws, c = concentration(xy, bin_m)
    n = len(c)
    peaks = [i for i in range(n) if c[i] >= c[(i - 1) % n] and c[i] > c[(i + 1) % n]]
    peaks.sort(key=lambda i: -c[i])
    chosen: list[float] = []
    for i in peaks:
        a = float(yaws[i])
        if all(axis_gap_deg(a, b) >= MIN_APART_DEG for b in chosen):
            chosen.append(a)
        if len(chosen) == top:
            break
    return chosen


def axis_gap_deg(a: float, b: float) -> float:
    """Angle (deg, 0..90) between two axes given as yaws (rad), modulo 180 degrees."""
    return abs((math.degrees(a - b) + 90.0) % 180.0 - 90.0)
