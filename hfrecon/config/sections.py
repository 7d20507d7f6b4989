"""The sections of the measurements and the target: what is read, where the target is, how
the workspace is laid out, how the target is found. Every default lives in hfrecon.config."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from hfrecon.config.fields import (
    Bool,
    Float,
    Int,
    Normal3,
    Size3,
    Vec3,
)


class Section(BaseModel):
    """A config section: unknown keys are errors, so a typo never passes silently; every value is
    checked here, once, so the algorithms can trust what they are given."""

    model_config = ConfigDict(extra="forbid", validate_assignment=True, allow_inf_nan=False)


class InputConfig(Section):
    points_topic: str | None = Field(
        default=None, description="Point-cloud topic; None picks the only one."
    )
    pose_topic: str | None = Field(
        default=None,
        description="PoseStamped/Odometry/PoseInFrame topic; None uses /tf when present.",
    )
    fixed_frame: str | None = Field(
        default=None, description="World frame of the TF tree; None picks its root (e.g. map)."
    )
    max_pose_gap_s: Float = Field(
        default=1.0,
        gt=0,
        description="Longest gap between pose samples that is interpolated across.",
    )
    max_points: int | None = Field(
        default=250_000,
        gt=0,
        description="Clouds with more points are thinned evenly to this many.",
    )


class SonarConfig(Section):
    """FLS images (ProjectedSonarImage) -> elevation arcs: the front end of hfrecon/io/fls_*."""

    aperture_from_message: Bool = Field(
        default=True, description="Vertical aperture from ping_info.tx_beamwidths when logged."
    )
    elevation_aperture_deg: Float = Field(
        default=20.0, gt=0, lt=180, description="Vertical aperture otherwise, deg."
    )
    arc_samples: Int = Field(default=8, ge=1, description="Points per arc across the aperture.")
    smooth_bins: Int = Field(default=3, ge=1, description="Range smoothing before CFAR, bins.")
    max_returns: Int = Field(default=2, ge=1, description="Returns kept per beam, nearest first.")
    cfar_train_m: Float = Field(default=1.0, gt=0, description="CFAR training window each side, m.")
    cfar_guard_m: Float = Field(default=0.15, ge=0, description="CFAR guard band each side, m.")
    cfar_scale: Float = Field(default=3.0, gt=0, description="Detection: pixel > this x CFAR mean.")
    min_intensity: Float = Field(
        default=0.2, ge=0, description="Detection floor, share of the ping's high percentile."
    )
    norm_percentile: Float = Field(
        default=99.9, gt=0, le=100, description="Percentile of a ping taken as its full scale."
    )
    min_snr: Float = Field(default=8.0, ge=0, description="Detection floor, x background mean.")
    near_field_m: Float = Field(default=0.5, ge=0, description="Returns nearer are ringing, m.")
    return_gap_m: Float = Field(default=0.5, gt=0, description="Least gap between returns, m.")
    secondary_fraction: Float = Field(
        default=0.5, gt=0, description="Later returns need this share of the first's intensity."
    )
    free_no_return: Bool = Field(
        default=False,
        description="A beam without a return is free space across its aperture up to the "
        "image's last range bin (arc_samples free-only rays).",
    )


class TargetConfig(Section):
    # no default box: a run without a target takes <log>.target.toml from beside the log
    center: Vec3 | None = Field(
        default=None,
        description="Target box centre in the world frame, m; None: <log>.target.toml.",
    )
    rpy_deg: Vec3 = Field(
        default=(0.0, 0.0, 0.0),
        description="Target orientation, roll/pitch/yaw in degrees (x fwd, z up).",
    )
    size: Size3 | None = Field(
        default=None, description="Target box full extent along target x, y, z, m; None: as center."
    )
    symmetry_normal: Normal3 = Field(
        default=(0.0, 1.0, 0.0),
        description="Normal of the target's mirror plane in the target frame (aircraft: y, port).",
    )
    symmetry_offset: Float = Field(
        default=0.0,
        description="Signed offset of the mirror plane along its normal, m (target frame).",
    )

    @property
    def given(self) -> bool:
        """True when the box is known (centre and size)."""
        return self.center is not None and self.size is not None


class WorkspaceConfig(Section):
    resolution: Float = Field(default=0.1, gt=0, description="Cell size of the output grids, m.")
    margin: Float = Field(default=0.5, ge=0, description="Margin added around the target box, m.")
    scene_padding: Float = Field(
        default=2.0, ge=0, description="How far beyond the target box the seen scene is mapped, m."
    )
    min_range: Float = Field(
        default=0.5, ge=0, description="Hits closer to the sensor are dropped, m."
    )
    max_range: Float = Field(
        default=40.0, gt=0, description="Hits farther from the sensor are dropped, m."
    )
    max_memory_gb: Float = Field(
        default=4.0,
        gt=0,
        description="Refuse a run whose grids would need more memory than this, GB "
        "(the sample logs need < 0.5).",
    )

    @model_validator(mode="after")
    def _ranges(self) -> WorkspaceConfig:
        if self.min_range >= self.max_range:
            raise ValueError(f"min_range {self.min_range} must be below max_range {self.max_range}")
        return self


class DetectConfig(Section):
    """Finding the target in the measured points (`hfrecon target`, `process --detect-target`)."""

    seabed_threshold: Float = Field(default=0.4, gt=0, description="Seabed inlier distance, m.")
    seabed_iterations: Int = Field(default=400, ge=1, description="Seabed RANSAC draws.")
    min_height: Float = Field(
        default=0.3, ge=0, description="Target points lie this far (or 3 sigma) above seabed, m."
    )
    cluster_voxel: Float = Field(default=0.4, gt=0, description="Cell of the target cluster, m.")
    cluster_min_hits: Int = Field(default=2, ge=1, description="Hits a cluster cell needs.")
    margin: Float = Field(default=0.05, ge=0, description="Added to each side of the box, m.")
    max_roll_deg: Float = Field(default=15.0, ge=0, le=45, description="Roll searched, deg.")
    mirror_cap: Float = Field(default=1.0, gt=0, description="Mirror distances truncated here, m.")
    mirror_sample: Int = Field(default=4000, ge=10, description="Points the mirror test uses.")
    min_symmetry_margin: Float = Field(
        default=0.3, ge=0, description="Plane trusted when this much better than any other."
    )
    max_view_gap_deg: Float = Field(
        default=150.0, ge=0, le=360, description="Plane trusted when seen from around it, deg."
    )
    thin_voxel: Float = Field(default=0.05, gt=0, description="Log points thinned to this, m.")
    unseen_half: Bool = Field(
        default=True, description="One-sided view: the box also holds the mirrored unseen half."
    )
    censor_band: Float = Field(
        default=0.3, ge=0, description="Top unseen: points this near the highest beam's reach, m."
    )
    censor_share: Float = Field(
        default=0.01, gt=0, le=1, description="Top unseen when this share of points is that near."
    )
    censored_height_ratio: Float = Field(
        default=0.33, ge=0, description="Top unseen: box height = this x length (0: seen height)."
    )
    censored_flat_ratio: Float = Field(
        default=0.0,
        ge=0,
        description="Top unseen on a flat top (no ridge: a hull, a box): box height = this x "
        "length (0: censored_height_ratio).",
    )
    footprint_height_quantile: Float = Field(
        default=30.0,
        ge=0,
        lt=100,
        description="Footprint heading from the points above this "
        "height percentile of the target (0: all).",
    )
    line_bin: Float = Field(
        default=0.25,
        ge=0,
        description="One-sided view: heading axes from the footprint's arms, strips this wide, "
        "m (0: the minimum-area rectangle's long side).",
    )
    heading_axes: Int = Field(
        default=2, ge=1, description="Heading axes the prior chooses among (one-sided view)."
    )
    plane_ridge: Bool = Field(
        default=True,
        description="One-sided view: the plane of symmetry where the target stands highest "
        "across the heading (held between the seen middle and far edge); false: by free space.",
    )
    plane_twin: Bool = Field(
        default=False,
        description="One-sided view: the plane between two parallel ridges (twin booms) when "
        "the highest points are most symmetric 0.5 m or more from the ridge.",
    )
    plane_fin: Bool = Field(
        default=False,
        description="One-sided view: the plane at the fin (the part standing above the "
        "fuselage) when within 0.4 m of the ridge; false: at the ridge.",
    )
    plane_fin_elevation: Float = Field(
        default=5.0,
        ge=0,
        le=90,
        description="One-sided view: the plane at the fin (as plane_fin) where the sensor "
        "sees the body's top from less than this elevation, deg (0: off).",
    )
    plane_fin_heading: Bool = Field(
        default=False,
        description="One-sided view, where the sensor sees the body's top from under "
        "plane_fin_elevation: the heading and the fin's carry to the middle along the ridge's "
        "line without the fin's strips (b737-port-far-yaw +0.063 F, a320-port-near -0.039).",
    )
    plane_mirror: Float = Field(
        default=0.8,
        ge=0,
        le=1,
        description="One-sided view: the plane where the cluster's mirror image lands on "
        "measured points most, when that share of the points more than 0.3 m from the plane "
        "is at least this (a view seeing both sides; 0: off, the ridge's).",
    )
    axis_mirror: Float = Field(
        default=0.1,
        ge=0,
        description="One-sided view: another heading axis than the prior's when its cluster's "
        "best mirror support is higher by this (0: off).",
    )
    ridge_yaw: Bool = Field(
        default=True,
        description="One-sided view: the heading turned onto the ridge's line (the fuselage's "
        "top), at most 10 deg; false: the footprint's arm.",
    )
    span_cell: Float = Field(
        default=0.5,
        ge=0,
        description="Seen from around: the box widened to the raised seabed cells (a low wing "
        "under the noise cut) on a grid of this cell, m (0: off).",
    )
    length_cell: Float = Field(
        default=0.0,
        ge=0,
        description="The box's length out to the slices across the heading holding 2 cells of "
        "this size (a tapering nose or tail), m (0: the points' 0.5-99.5 percentiles).",
    )
    length_quantile: Float = Field(
        default=0.5,
        ge=0,
        lt=50,
        description="The box's length: the cluster's points between this percentile and "
        "100 minus it along the heading.",
    )
    wing_roll_deg: Float = Field(
        default=8.0,
        ge=0,
        description="One-sided view: the box rolled to its near wing's slope when that is at "
        "least this, deg (0: roll 0).",
    )
    wing_droop_deg: Float = Field(
        default=5.0,
        ge=0,
        description="One-sided view: the box rolled to its near wing's slope also when the wing "
        "falls away from the fuselage by at least this, deg (a dihedral only lifts the tip; "
        "0: off; the ten unrolled one-sided suite aircraft read -2.9 at most).",
    )
    wing_dihedral_deg: Float = Field(
        default=0.0,
        ge=0,
        description="Where the wing's droop rolls the box (wing_droop_deg): the roll is the "
        "slope less this, the near wing's dihedral assumed, deg (one suite dive only: 0).",
    )
    wing_roll_fin: Bool = Field(
        default=True,
        description="Where the near wing rolls a one-sided box (wing_roll_deg, wing_droop_deg): "
        "the roll is the tail fin's lean when a fin is found (it has no dihedral).",
    )
    flank_yaw: Float = Field(
        default=0.0,
        ge=0,
        le=1,
        description="A flat-topped one-sided view (no ridge; with ridge_yaw): the heading along "
        "the seen flank over this middle share of the length (0: off).",
    )
    flank_outer: Float = Field(
        default=0.0,
        ge=0,
        description="A flat-topped one-sided view (no ridge; with ridge_yaw): the heading along "
        "the outermost straight run of the seen flank, strips this far (m) inside the line "
        "left out (a hull's tapering ends; 0: off; replaces flank_yaw).",
    )
    refine_radius: Float = Field(
        default=5.0, gt=0, description="--refine-target looks this far around the given box, m."
    )
    nose_tail_margin: Float = Field(
        default=0.2, ge=0, description="Log-likelihood gain (nats/point) that decides nose/tail."
    )
    nose_tail_cue: Float = Field(
        default=0.05,
        ge=0,
        description="Taper (tail end higher, over the top) that must agree with the likelihood "
        "for nose/tail to be resolved.",
    )
    frame_step: Float = Field(
        default=0.0,
        ge=0,
        description="One-sided view: the box's plane offset and height searched by the gate "
        "score in steps of this x length (0: not searched; 0.05 lost F on the suite).",
    )
    plane_prior: Literal["off", "likelihood", "chamfer"] = Field(
        default="off",
        description="One-sided view, prior in: the plane offset (the ridge's, the fin's, every "
        "0.1 m within 0.3 m) by the prior's likelihood of the box's points, or by their distance "
        "to its completion (chamfer); off: the ridge's.",
    )
    frame_height: Bool = Field(
        default=True, description="The frame search moves the box's height too (after its plane)."
    )
    frame_margin: Float = Field(
        default=0.1,
        ge=0,
        description="A frame move is kept when it raises the gate score this much.",
    )
