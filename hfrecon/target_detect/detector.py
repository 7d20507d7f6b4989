"""The detector's settings, unpacked from the config's `[detect]` section (the one place their
defaults live), and the calls that use them."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING

import numpy as np

from hfrecon.target_detect.fit import Detection, above_plane, detect_target, fit_seabed

if TYPE_CHECKING:
    from hfrecon.config import DetectConfig

SEABED_FIT_POINTS = 20_000  # the seabed plane of a big cloud is fitted to an even subsample


@dataclass(frozen=True, kw_only=True)
class Detector:
    """`detect_target` with the settings of a `DetectConfig`."""

    seabed_threshold: float
    seabed_iterations: int
    min_height: float
    cluster_voxel: float
    cluster_min_hits: int
    margin: float
    max_roll_deg: float
    mirror_cap: float
    mirror_sample: int
    min_symmetry_margin: float
    max_view_gap_deg: float
    unseen_half: bool
    censor_band: float
    censor_share: float
    censored_height_ratio: float
    footprint_height_quantile: float
    line_bin: float
    heading_axes: int
    plane_ridge: bool
    plane_twin: bool
    plane_fin: bool
    ridge_yaw: bool
    span_cell: float
    length_cell: float
    length_quantile: float = 0.5
    wing_roll_deg: float = 0.0
    plane_mirror: float = 0.0
    plane_fin_elevation: float = 0.0
    plane_fin_heading: bool = False
    wing_droop_deg: float = 0.0
    wing_dihedral_deg: float = 0.0
    wing_roll_fin: bool = False
    flank_yaw: float = 0.0
    flank_outer: float = 0.0
    censored_flat_ratio: float = 0.0

    @classmethod
    def from_config(cls, cfg: DetectConfig) -> Detector:
        """The detection settings of the `[detect]` section."""
        return cls(
            seabed_threshold=cfg.seabed_threshold,
            seabed_iterations=cfg.seabed_iterations,
            min_height=cfg.min_height,
            cluster_voxel=cfg.cluster_voxel,
            cluster_min_hits=cfg.cluster_min_hits,
            margin=cfg.margin,
            max_roll_deg=cfg.max_roll_deg,
            mirror_cap=cfg.mirror_cap,
            mirror_sample=cfg.mirror_sample,
            min_symmetry_margin=cfg.min_symmetry_margin,
            max_view_gap_deg=cfg.max_view_gap_deg,
            unseen_half=cfg.unseen_half,
            censor_band=cfg.censor_band,
            censor_share=cfg.censor_share,
            censored_height_ratio=cfg.censored_height_ratio,
            footprint_height_quantile=cfg.footprint_height_quantile,
            line_bin=cfg.line_bin,
            heading_axes=cfg.heading_axes,
            plane_ridge=cfg.plane_ridge,
            plane_twin=cfg.plane_twin,
            plane_fin=cfg.plane_fin,
            ridge_yaw=cfg.ridge_yaw,
            span_cell=cfg.span_cell,
            length_cell=cfg.length_cell,
            length_quantile=cfg.length_quantile,
            wing_roll_deg=cfg.wing_roll_deg,
            plane_mirror=cfg.plane_mirror,
            plane_fin_elevation=cfg.plane_fin_elevation,
            plane_fin_heading=cfg.plane_fin_heading,
            wing_droop_deg=cfg.wing_droop_deg,
            wing_dihedral_deg=cfg.wing_dihedral_deg,
            wing_roll_fin=cfg.wing_roll_fin,
            flank_yaw=cfg.flank_yaw,
            flank_outer=cfg.flank_outer,
            censored_flat_ratio=cfg.censored_flat_ratio,
        )

    def __call__(
        self, points, *, origins=None, near=None, radius=None, heading=None, roll=None
    ) -> Detection:
        """The target in world points (N, 3) (sensor `origins` (N, 3) tell a one-sided view;
        `heading`, `roll` in rad: the axis and roll a one-sided view uses, see `detect_target`)."""
        kw = asdict(self)
        min_roll = kw.pop("wing_roll_deg")
        droop, dihedral = kw.pop("wing_droop_deg"), kw.pop("wing_dihedral_deg")
        fin = kw.pop("wing_roll_fin")
        det = detect_target(
            points, origins=origins, near=near, radius=radius, heading=heading, roll=roll, **kw
        )
        if self.plane_mirror > 0 and origins is not None and det.axes_deg:
            from hfrecon.target_detect.mirror_plane import refine_yaw
            from hfrecon.target_detect.unseen import ridge_y

            # a view that sees both sides (the mirror places the plane): the heading by it too,
            # tried on the box before the ridge's turn as well (c337: the turn onto a boom's
            # line, 2 deg the wrong way, takes the support under the threshold)
            yaw = refine_yaw(det, origins, self.plane_mirror, ridge_y)
            if yaw is None and self.ridge_yaw:
                unturned = detect_target(
                    points, origins=origins, near=near, radius=radius, heading=heading,
                    roll=roll, **(kw | {"ridge_yaw": False}),
                )  # fmt: skip
                yaw = refine_yaw(unturned, origins, self.plane_mirror, ridge_y)
            if yaw is not None:
                kw["ridge_yaw"], heading = False, yaw
                det = detect_target(
                    points, origins=origins, near=near, radius=radius, heading=yaw, roll=roll,
                    **kw,
                )  # fmt: skip
        if roll is None and (min_roll > 0 or droop > 0) and origins is not None and det.axes_deg:
            from hfrecon.target_detect.wing_roll import wing_roll

            # a one-sided view fitted at roll 0: refitted at its near wing's roll
            min_deg = min_roll if min_roll > 0 else float("inf")
            est = wing_roll(det, origins, min_deg, droop, dihedral, fin)
            if est is not None:
                yaw = math.radians(det.rpy_deg[2]) if heading is None else heading
                det = detect_target(
                    points, origins=origins, near=near, radius=radius, heading=yaw, roll=est, **kw
                )
        return det

    def above_seabed(self, points: np.ndarray) -> np.ndarray:
        """(N,) bool: the points above the seabed plane fitted to them (all of them when no
        near-horizontal plane is found, e.g. a cloud of the target alone)."""
        from hfrecon.errors import InputError

        p = np.asarray(points, float)
        if len(p) < 10:
            return np.ones(len(p), bool)
        fit = p[:: max(1, len(p) // SEABED_FIT_POINTS)]  # a plane needs no more
        try:
            n, d, _ = fit_seabed(
                fit, threshold=self.seabed_threshold, iterations=self.seabed_iterations
            )
        except InputError:
            return np.ones(len(p), bool)
        mask, _ = above_plane(p, n, d, min_height=self.min_height, fallback=self.seabed_threshold)
        return mask
