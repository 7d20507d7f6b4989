"""Refine a given target box: detect again near it and say how far it moved.

The detection looks only inside a circle around the given box's centre (radius: half the
box's horizontal diagonal plus `refine_radius`), so another object on the seabed does not take
over. The given heading carries the nose direction, which the points cannot (a plane of
symmetry holds the heading modulo 180 degrees): the refined heading is the detected one
turned, if need be, by 180 degrees to lie within 90 degrees of the given one.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from hfrecon.geometry import rpy_matrix
from hfrecon.target_detect.fit import Detection
from hfrecon.target_detect.nose_tail import turned


def search_circle(center, size, refine_radius: float) -> tuple[tuple[float, float], float]:
    """((x, y), radius) of the circle the refinement looks in."""
    return (float(center[0]), float(center[1])), 0.5 * math.hypot(size[0], size[1]) + refine_radius


def heading_deg(rpy_a, rpy_b) -> float:
    """Angle (deg) between the x axes (the headings) of two rotations."""
    xa, xb = rpy_matrix(rpy_a)[:, 0], rpy_matrix(rpy_b)[:, 0]
    return math.degrees(math.acos(float(np.clip(xa @ xb, -1.0, 1.0))))


def keep_nose(det: Detection, given_rpy) -> Detection:
    """The detection with its heading within 90 degrees of the given one."""
    if heading_deg(det.rpy_deg, given_rpy) <= 90.0:
        return det
    n = tuple(-v for v in det.symmetry_normal_world)
    return dataclasses.replace(det, rpy_deg=turned(det.rpy_deg), symmetry_normal_world=n)


def moved(given, det: Detection) -> dict:
    """How far the refined box is from the given one: centre (m), heading (deg), size (%)."""
    c0, s0 = np.asarray(given["center"], float), np.asarray(given["size"], float)
    size_pct = (np.asarray(det.size) - s0) / s0 * 100.0
    return {
        "centre_m": round(float(np.linalg.norm(np.asarray(det.center) - c0)), 4),
        "heading_deg": round(heading_deg(det.rpy_deg, given["rpy_deg"]), 3),
        "size_pct": [round(float(v), 2) for v in size_pct],
    }
