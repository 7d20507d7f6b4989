"""The one configuration tree of a reconstruction run. Every default lives here, with a description;
`pipelines/*.toml` files and `--set section.key=value` overrides change it, in that order."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from hfrecon.config_io import _deep_merge, _parse_override, read_toml
from hfrecon.config_io import describe_fields as describe_fields
from hfrecon.config_io import to_toml as to_toml
from hfrecon.config_types import (
    Bool,
    Experts,
    Float,
    Int,
    Matrix3,
    Normal3,
    Size3,
    Stem,
    Vec3,
    removed_enabled,
)
from hfrecon.errors import ConfigError
from hfrecon.fusion import RuleName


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


class HilbertConfig(Section):
    length_scale: Size3 = Field(
        default=(0.15, 0.15, 0.15), description="RBF length scales l, m; L = diag(l^2)."
    )
    length_scale_full: Matrix3 | None = Field(
        default=None,
        description="Full 3x3 length-scale matrix L, m^2; overrides length_scale if given.",
    )
    neighbours: Int = Field(
        default=27, ge=1, description="k nearest anchors that contribute; >= 27 = all within reach."
    )
    neighbour_search: Literal["hash", "kdtree"] = Field(
        default="hash", description="Anchor look-up: lattice hash (O(1)) or KD-tree."
    )
    anchor_spacing: Float = Field(
        default=0.1,
        gt=0,
        description="Anchors closer than this are merged, m (tied to the length scale).",
    )
    free_per_metre: Float = Field(default=1.0, ge=0, description="Free samples per metre of ray.")
    free_per_ray: Int = Field(default=0, ge=0, description="Free samples per ray; used when > 0.")
    free_margin: Float = Field(
        default=1.0, ge=0, description="Free samples stop this short of the hit, m."
    )
    free_margin_range: Float = Field(
        default=0.0, ge=0, description="Extra stop short of the hit per m of range (noise), m/m."
    )
    free_cone_deg: Float = Field(
        default=0.0, ge=0, lt=45, description="Free samples spread off the ray (std), deg."
    )
    free_window: Float = Field(
        default=3.0,
        ge=0,
        description="Free samples only this far before the stop, m; 0 = whole ray.",
    )
    sparse_free_anchors: Bool = Field(
        default=True,
        description="Free samples add an anchor only where none is in the 27 cells around.",
    )
    feature_norm: Literal["none", "sum"] = Field(
        default="none",
        description="Feature normalisation: none, or divide by the kernel sum when > 1.",
    )
    learning_rate: Float = Field(default=0.5, gt=0, description="SGD learning rate eta.")
    preconditioner: Literal["identity", "adagrad"] = Field(
        default="identity",
        description="Preconditioner A_i of the SGD step (the seed uses identity).",
    )
    regulariser: Literal["l2", "elastic_net"] = Field(default="l2", description="Weight penalty.")
    reg_lambda: Float = Field(default=1e-4, ge=0, description="Regularisation constant lambda.")
    l1_ratio: Float = Field(
        default=0.5, ge=0, le=1, description="Elastic-net share of the L1 term."
    )
    epochs: Int = Field(default=1, ge=1, description="Passes over each frame's dataset.")
    minibatch: Int = Field(default=1024, ge=1, description="SGD minibatch size.")
    anchor_prior: Float = Field(
        default=0.0, le=0, description="Weight a new anchor starts at (log-odds); 0 = seed's."
    )
    readout: Literal["logit", "evidence"] = Field(
        default="logit",
        description="P from w.phi: logit = sigmoid; evidence = weak hits just above 0.5.",
    )
    weak_band: Float = Field(
        default=0.02, gt=0, lt=0.5, description="Evidence readout: weak hits in (0.5, 0.5+band)."
    )


class PriorConfig(Section):
    weights: str = Field(
        default="default",
        description="Prior weights file; 'default' is the aircraft prior shipped.",
    )
    min_points: Int = Field(
        default=200, ge=1, description="Measured target points needed before the prior first runs."
    )
    regrow_fraction: Float = Field(
        default=3.0, ge=0, description="Run again when the target cloud grew by this share since."
    )
    encoder_points: Int = Field(
        default=2048, ge=16, description="Points fed to the encoder (subsampled)."
    )
    mirror_input: Bool = Field(
        default=False, description="Feed the encoder the measured points plus their mirror image."
    )
    num_samples: Int = Field(
        default=512, ge=1, description="Completion samples decoded from the flow."
    )
    temperature: Float = Field(
        default=0.8, gt=0, description="Std of the Gaussian decoded samples."
    )
    mass: Float = Field(
        default=0.9,
        gt=0,
        lt=1,
        description="Share of the shape's probability mass that P_g >= 0.5 holds.",
    )
    atol: Float = Field(default=1e-3, gt=0, description="ODE solver absolute tolerance (decoding).")
    rtol: Float = Field(default=1e-3, gt=0, description="ODE solver relative tolerance (decoding).")
    chunk: Int = Field(default=8192, ge=1, description="Query points per solver call.")
    dtype: Literal["float32", "float64"] = Field(
        default="float32",
        description="Float type of the flow at run time (float64 for conformance).",
    )
    occupancy_tol: Float = Field(
        default=1e-3, gt=0, description="ODE atol = rtol for P_g (measured P_g error about 5e-3)."
    )
    calibration_samples: Int = Field(
        default=512,
        ge=16,
        description="Decoded samples that calibrate the density -> P_g map per latent.",
    )
    grid_eps: Float = Field(
        default=0.005,
        gt=0,
        lt=0.5,
        description="P_g below which a grid's unevaluated rim stops growing.",
    )
    calibration_seed: Int = Field(
        default=0,
        ge=0,
        description="Seed of the decoded samples that calibrate P_g (same seed, same P_g).",
    )
    grid_mode: Literal["coarse", "band"] = Field(
        default="coarse",
        description="P_g grid: 'coarse' at fusion.prior_resolution, interpolated; 'band' adds the "
        "flow at cell resolution near the measured/mirrored surface and the prior's own surface.",
    )
    band_width: Float = Field(
        default=0.3, gt=0, description="Half-width of grid_mode 'band' around measured points, m."
    )
    threads: Int = Field(
        default=1, ge=0, description="Torch threads for the prior; 0 = torch's default (all cores)."
    )
    gate: Bool = Field(
        default=True, description="Weigh the prior by how well it explains the measured points."
    )
    gate_points: Int = Field(
        default=256, ge=16, description="Measured points whose log-likelihood the gate scores."
    )
    gate_draws: Int = Field(
        default=3, ge=1, description="Encoder draws the gate's score is averaged over."
    )
    gate_trim: Float = Field(
        default=0.1, ge=0, lt=0.5, description="Share trimmed off each end of the gate's mean."
    )
    gate_full_quantile: Float = Field(
        default=0.01, description="Train views' score quantile (card) from which weight is 1."
    )
    gate_zero_quantile: Float = Field(
        default=0.01, description="Train views' score quantile (card) the zero point is below."
    )
    gate_seabed_threshold: Float = Field(
        default=0.15, gt=0, description="Seabed inlier distance of the gate's seabed fit, m."
    )
    gate_zero_margin: Float = Field(
        default=0.5, ge=0, description="Weight 0 this many nats below gate_zero_quantile's score."
    )

    @model_validator(mode="before")
    @classmethod
    def _no_enabled(cls, data: Any) -> Any:
        return removed_enabled("prior", data)


class MirrorConfig(Section):
    seabed_clearance: Float | None = Field(
        default=0.4,
        ge=0,
        description="Cells this close above the seabed (or mirrored from there) are not mirrored, "
        "m; None mirrors everything.",
    )

    @model_validator(mode="before")
    @classmethod
    def _no_enabled(cls, data: Any) -> Any:
        return removed_enabled("mirror", data)


class FusionConfig(Section):
    rule: RuleName = Field(
        default="counts_x_fused", description="Fusion rule (see hfrecon.fusion.RULES)."
    )
    experts: Experts = Field(
        default=["hilbert", "prior", "mirror", "counts"],
        min_length=1,
        description="Experts fused inside the target box; only these are computed.",
    )
    prior_resolution: Float = Field(
        default=1.0,
        gt=0,
        description="Cell size P_g is evaluated at (then trilinear onto the grid), m; "
        "the flow costs ~2.5 ms a cell.",
    )
    count_scale: Float = Field(
        default=1.5, gt=0, description="Count expert P_c = 1 - exp(-hits / scale), hits + mirrored."
    )
    count_floor: Float = Field(
        default=0.5, ge=0, le=0.5, description="counts_x_fused: P_c raised to this first (0: none)."
    )


class MeshConfig(Section):
    level: Float = Field(
        default=0.6, gt=0, lt=1, description="Marching-cubes iso level on P(occupied)."
    )
    min_component_faces: Int = Field(
        default=20, ge=0, description="Connected components with fewer faces are removed."
    )
    smooth_iterations: Int = Field(default=0, ge=0, description="Taubin smoothing iterations.")
    decimate_faces: Int = Field(
        default=0, ge=0, description="Decimate to this many faces; 0 keeps all."
    )
    ridge: Bool = Field(
        default=True, description="Thin the fused grid to the ridge of P before meshing."
    )
    ridge_sigma: Float = Field(
        default=0.7, ge=0, description="Gaussian smoothing of P for the ridge test, cells."
    )

    @model_validator(mode="after")
    def _ridge_level(self) -> MeshConfig:
        if self.ridge and not 0.5 < self.level < 1.0:
            raise ValueError(f"ridge needs level in (0.5, 1), got {self.level} (or ridge=false)")
        return self


class OutputConfig(Section):
    name: Stem | None = Field(
        default=None, description="Output file stem; None uses the log's name."
    )
    every: Int = Field(
        default=50, ge=1, description="Query the grids, fuse, mesh and write them every N frames."
    )
    rerun: Bool = Field(default=True, description="Write the Rerun recording (.rrd).")
    mcap: Bool = Field(default=True, description="Write the Foxglove-viewable MCAP.")
    display_threshold: Float = Field(
        default=0.5, ge=0, le=1, description="Cells above this probability are shown as voxels."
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
    refine_radius: Float = Field(
        default=5.0, gt=0, description="--refine-target looks this far around the given box, m."
    )
    nose_tail_margin: Float = Field(
        default=0.2, ge=0, description="Log-likelihood gain (nats/point) that decides nose/tail."
    )


class PipelineConfig(Section):
    """Everything a `hfrecon process` run depends on."""

    seed: Int = Field(
        default=0, ge=0, description="Seed of every random choice (same seed, same output)."
    )
    max_frames: Int | None = Field(default=None, ge=1, description="Stop after this many frames.")
    input: InputConfig = InputConfig()
    target: TargetConfig = TargetConfig()
    workspace: WorkspaceConfig = WorkspaceConfig()
    hilbert: HilbertConfig = HilbertConfig()
    prior: PriorConfig = PriorConfig()
    mirror: MirrorConfig = MirrorConfig()
    fusion: FusionConfig = FusionConfig()
    meshing: MeshConfig = MeshConfig()
    output: OutputConfig = OutputConfig()
    sonar: SonarConfig = SonarConfig()
    detect: DetectConfig = DetectConfig()


def load_config(
    pipelines: list[Path] | None = None, overrides: list[str] | None = None
) -> PipelineConfig:
    """Defaults, then each pipeline file in order, then each --set override."""
    data: dict[str, Any] = {}
    for path in pipelines or []:
        data = _deep_merge(data, read_toml(path))
    for item in overrides or []:
        data = _deep_merge(data, _parse_override(item))
    try:
        return PipelineConfig.model_validate(data)
    except ValidationError as e:
        first = e.errors()[0]
        where = ".".join(str(p) for p in first["loc"])
        raise ConfigError(f"config {where}: {first['msg']} ({len(e.errors())} error(s))") from None
