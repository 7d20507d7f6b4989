"""Fake detections whose cluster has a known taper (for the nose/tail tests): a flat-topped
box (no taper), or one with a fin at one end (the tall end is the tail)."""

import dataclasses
import math

import numpy as np
from pipeline_fakes import fake_detection

from hfrecon.target_detect.fit import Detection


def shaped_detection(yaw: float, fin: str = "") -> Detection:
    """`fake_detection(yaw)` (10 x 8 x 3 m box, centre (0, 0, 1), seabed z = 0) whose points are
    a fuselage-like slab along the heading, flat-topped (`fin=""`), or with a fin 1.5 m taller
    at its -x end (`fin="-x"`: nose at +x) or its +x end (`fin="+x"`)."""
    rng = np.random.default_rng(0)
    n = 4000
    local = np.c_[rng.uniform(-5, 5, n), rng.uniform(-1, 1, n), rng.uniform(0.3, 2.0, n)]
    if fin:
        end = -1.0 if fin == "-x" else 1.0
        f = np.c_[end * rng.uniform(3.8, 5.0, 600), rng.uniform(-0.1, 0.1, 600),
                  rng.uniform(2.0, 3.5, 600)]  # fmt: skip
        local = np.concatenate([local, f])
    a = math.radians(yaw)
    R = np.array([[math.cos(a), -math.sin(a), 0.0], [math.sin(a), math.cos(a), 0.0], [0, 0, 1]])
    return dataclasses.replace(fake_detection(yaw), points=local @ R.T)
