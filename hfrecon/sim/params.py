"""Every parameter of a simulated dive, with its default and a description (the CLI options of
`hfrecon simulate` are generated from this model, so defaults live only here)."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

TrajectoryKind = Literal["side-pass", "orbit", "lawnmower"]


class SimParams(BaseModel):
    """One simulated dive: target and seabed, trajectory, sonar, noise, ground truth."""

    model_config = ConfigDict(extra="forbid")

    # target and seabed
    length: float | None = Field(
        default=None,
        gt=0,
        description="Scale the target to this length (nose to tail), m; unset: the mesh keeps "
        "its own size (its units taken as metres).",
    )
    target_yaw_deg: float = Field(default=0.0, description="Target heading in the world, degrees.")
    target_roll_deg: float = Field(
        default=0.0, description="Target roll (wreck lying tilted), degrees."
    )
    target_pitch_deg: float = Field(
        default=0.0, description="Target pitch (nose up/down), degrees."
    )
    burial: float = Field(
        default=0.0, ge=0, description="How deep the target's lowest point is buried, m."
    )
    seabed: bool = Field(default=True, description="Put a seabed under the target.")
    seabed_size: float = Field(
        default=120.0, gt=0, description="Side of the square seabed patch, m."
    )
    seabed_resolution: float = Field(default=1.0, gt=0, description="Seabed grid spacing, m.")
    seabed_roughness: float = Field(
        default=0.15, ge=0, description="Seabed height std (smooth bumps), m."
    )
    # trajectory
    trajectory: TrajectoryKind = Field(default="side-pass", description="Vehicle path.")
    speed: float = Field(default=0.8, gt=0, description="Vehicle speed along the path, m/s.")
    altitude: float = Field(
        default=4.0, gt=0, description="Vehicle height above the mean seabed, m."
    )
    standoff: float = Field(
        default=9.0,
        gt=0,
        description="Side pass / lawnmower: distance of the (first) line from the "
        "target's centreline, m.",
    )
    side: Literal["port", "starboard"] = Field(
        default="port", description="Side pass: the target's side the vehicle passes along."
    )
    pass_length: float | None = Field(
        default=None,
        gt=0,
        description="Side pass / lawnmower line length, m; unset: 2 x length + 10.",
    )
    radius: float | None = Field(
        default=None,
        gt=0,
        description="Orbit radius around the target centre, m; unset: 0.6 x length + standoff.",
    )
    lines: int = Field(default=3, ge=1, description="Lawnmower: number of lines.")
    line_spacing: float = Field(
        default=8.0, gt=0, description="Lawnmower: distance between lines, m."
    )
    duration: float | None = Field(
        default=None, gt=0, description="Dive duration, s; unset: the whole path once."
    )
    rate: float = Field(default=5.0, gt=0, description="Sonar frame rate, Hz.")
    pose_rate: float = Field(
        default=20.0, gt=0, description="Rate of /tf and /odom, Hz (an integer multiple of rate)."
    )
    start_time: float = Field(
        default=1_700_000_000.0,
        ge=0,
        description="Stamp of the first message, s since the Unix epoch.",
    )
    # sonar
    azimuth_fov_deg: float = Field(
        default=130.0, gt=0, lt=360, description="Horizontal aperture, deg."
    )
    elevation_fov_deg: float = Field(
        default=20.0, gt=0, lt=180, description="Vertical aperture, deg."
    )
    beams: int = Field(default=256, ge=1, description="Azimuth beams.")
    elevation_samples: int = Field(
        default=6, ge=1, description="Rays per beam per frame (stratified, jittered in elevation)."
    )
    min_range: float = Field(default=1.0, ge=0, description="Sonar minimum range, m.")
    max_range: float = Field(default=30.0, gt=0, description="Sonar maximum range, m.")
    sonar_tilt_deg: float = Field(default=20.0, description="Sonar tilt below the horizontal, deg.")
    sonar_yaw_deg: float | None = Field(
        default=None,
        description="Sonar mount yaw (left positive), deg; unset: towards the target "
        "(side pass -70 or +70, orbit +90, lawnmower 0).",
    )
    sonar_offset: tuple[float, float, float] = Field(
        default=(0.6, 0.0, -0.2), description="Sonar position in base_link, m."
    )
    # noise (each Gaussian noise is clipped at noise_clip standard deviations)
    range_noise: float = Field(default=0.03, ge=0, description="Range noise std, m.")
    azimuth_noise_deg: float = Field(default=0.2, ge=0, description="Azimuth noise std, deg.")
    elevation_noise_deg: float = Field(default=1.0, ge=0, description="Elevation noise std, deg.")
    noise_clip: float = Field(default=3.0, gt=0, description="Noise is clipped at this many stds.")
    outlier_rate: float = Field(
        default=0.01,
        ge=0,
        le=1,
        description="Share of returns replaced by speckle anywhere in the FOV.",
    )
    drift_xy: float = Field(
        default=0.02, ge=0, description="Localisation drift random walk, horizontal, m/sqrt(s)."
    )
    drift_z: float = Field(
        default=0.005, ge=0, description="Localisation drift random walk, depth, m/sqrt(s)."
    )
    drift_yaw_deg: float = Field(
        default=0.05, ge=0, description="Heading drift random walk, deg/sqrt(s)."
    )
    seed: int = Field(default=0, description="Seed of every random draw (same seed, same bytes).")
    # ground truth
    surface_density: float = Field(
        default=40.0, gt=0, description="Ground-truth surface samples per square metre of target."
    )
    surface_count: int | None = Field(
        default=None,
        ge=1,
        description="Ground-truth surface samples in total; overrides the density.",
    )
    seen_radius: float = Field(
        default=0.25,
        gt=0,
        description="A surface sample is seen when a noise-free target hit lies this close, m.",
    )

    def check(self) -> None:
        """Cross-field checks (one-line ConfigError)."""
        from hfrecon.errors import ConfigError

        ratio = self.pose_rate / self.rate
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ConfigError(
                f"pose_rate {self.pose_rate} Hz must be an integer multiple of rate {self.rate} Hz"
            )
        if self.min_range >= self.max_range:
            raise ConfigError(
                f"min_range {self.min_range} must be below max_range {self.max_range}"
            )
