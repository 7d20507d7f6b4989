"""One simulated dive end to end: scene, trajectory, drifting navigation, sonar frames streamed
into a ROS 2 MCAP, then the ground truth (`.truth.npz`) and the a-priori target preset
(`.target.toml`)."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hfrecon.atomic import interrupts_remove_partials, write_text
from hfrecon.errors import OutputError
from hfrecon.geometry import make_T, rpy_matrix
from hfrecon.sim.fls import FlsImager, ImageModel
from hfrecon.sim.params import SimParams
from hfrecon.sim.sonar import TARGET_ID, SonarModel, SonarSimulator
from hfrecon.sim.targets import Scene, build_scene, named_target
from hfrecon.sim.trajectory import (
    Trajectory,
    follow_path,
    lawnmower_path,
    orbit_path,
    side_pass_path,
)
from hfrecon.sim.truth import SeenTracker, sample_surface
from hfrecon.sim.writer import DiveWriter
from hfrecon.truth import Truth
from hfrecon.types import Mesh

# what the package's copyright file says (no model there names an author of its own)
FG_ATTRIBUTION = (
    "FlightGear AI aircraft data (Debian package flightgear-data-ai 1:2020.3.16+dfsg-1), "
    "Copyright 1999-2017 Curtis L. Olson and the FlightGear team, GPL-2.0-or-later"
)


@dataclass(frozen=True)
class DiveSummary:
    """What a simulated dive wrote and how much of the target it saw."""

    mcap: Path
    truth: Path
    target_toml: Path
    frames: int
    duration_s: float
    points: int
    target_points: int
    outliers: int
    seen_fraction: float


def output_paths(out: Path) -> tuple[Path, Path, Path]:
    """X.mcap -> (X.mcap, X.truth.npz, X.target.toml)."""
    stem = out.name[: -len(".mcap")] if out.name.endswith(".mcap") else out.name
    return out, out.with_name(stem + ".truth.npz"), out.with_name(stem + ".target.toml")


def vehicle_trajectory(scene: Scene, p: SimParams) -> Trajectory:
    """True base_link poses at the pose rate for the chosen path, in the target's heading."""
    # a mesh that kept its own size (no --length): the paths scale with its real length
    length = p.length if p.length is not None else float(scene.target_size[0])
    L = p.pass_length if p.pass_length is not None else 2 * length + 10
    if p.trajectory == "side-pass":
        path = side_pass_path(L, p.standoff, p.side)
    elif p.trajectory == "orbit":
        path = orbit_path(p.radius if p.radius is not None else 0.6 * length + p.standoff)
    else:
        path = lawnmower_path(L, p.lines, p.line_spacing, p.standoff)
    c = scene.center
    T_world_path = make_T(rpy_matrix([0, 0, p.target_yaw_deg]), [c[0], c[1], 0.0])
    return follow_path(
        path,
        z=p.altitude,
        speed=p.speed,
        rate=p.pose_rate,
        start_ns=int(round(p.start_time * 1e9)),
        duration=p.duration,
        T_world_path=T_world_path,
    )


def sonar_mount(p: SimParams) -> np.ndarray:
    """T_base_sonar: the mount offset, yawed towards the target and tilted down."""
    yaw = p.sonar_yaw_deg
    if yaw is None:
        yaw = {"side-pass": -70.0 if p.side == "port" else 70.0, "orbit": 90.0}.get(
            p.trajectory, 0.0
        )
    return make_T(rpy_matrix([0.0, p.sonar_tilt_deg, yaw]), np.asarray(p.sonar_offset, float))


def drift(true: Trajectory, p: SimParams, rng: np.random.Generator) -> np.ndarray:
    """Logged poses (K, 4, 4): the true ones plus a random walk in x, y, z and yaw from zero."""
    k = len(true.stamps_ns)
    dt = 1.0 / p.pose_rate
    sig = np.array([p.drift_xy, p.drift_xy, p.drift_z, np.radians(p.drift_yaw_deg)])
    steps = rng.normal(0, 1, (k, 4)) * sig * np.sqrt(dt)
    steps[0] = 0.0
    walk = np.cumsum(steps, axis=0)
    logged = true.T_world_base.copy()
    for i in range(k):
        logged[i, :3, :3] = rpy_matrix([0, 0, np.degrees(walk[i, 3])]) @ logged[i, :3, :3]
        logged[i, :3, 3] += walk[i, :3]
    return logged


def body_twist(stamps_ns: np.ndarray, T_world_base: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Linear (K, 3) and angular (K, 3) velocity in base_link by finite differences."""
    t = (stamps_ns - stamps_ns[0]) * 1e-9
    if len(t) < 2:
        return np.zeros((len(t), 3)), np.zeros((len(t), 3))
    v_world = np.gradient(T_world_base[:, :3, 3], t, axis=0)
    v_body = np.einsum("kji,kj->ki", T_world_base[:, :3, :3], v_world)
    yaw = np.unwrap(np.arctan2(T_world_base[:, 1, 0], T_world_base[:, 0, 0]))
    w = np.zeros_like(v_body)
    w[:, 2] = np.gradient(yaw, t)
    return v_body, w


def sonar_model(p: SimParams) -> SonarModel:
    """The SonarModel of these parameters (angles to radians)."""
    return SonarModel(
        azimuth_fov=np.radians(p.azimuth_fov_deg),
        elevation_fov=np.radians(p.elevation_fov_deg),
        beams=p.beams,
        elevation_samples=p.elevation_samples,
        min_range=p.min_range,
        max_range=p.max_range,
        range_noise=p.range_noise,
        azimuth_noise=np.radians(p.azimuth_noise_deg),
        elevation_noise=np.radians(p.elevation_noise_deg),
        noise_clip=p.noise_clip,
        outlier_rate=p.outlier_rate,
    )


def target_toml_text(scene: Scene, p: SimParams, source: str) -> str:
    """The pipeline preset holding the target's a-priori pose and box."""
    import tomli_w

    body = tomli_w.dumps(
        {
            "target": {
                "center": [round(float(x), 6) for x in scene.center],
                "rpy_deg": [p.target_roll_deg, p.target_pitch_deg, p.target_yaw_deg],
                "size": [round(float(x), 6) for x in scene.target_size],
            }
        }
    )
    return f"# a-priori target of a dive simulated by hfrecon simulate from {source}\n{body}"


def simulate_dive(
    target: str | Path | Mesh,
    params: SimParams,
    out: str | Path,
    *,
    force: bool = False,
    command: str = "",
    attribution: str | None = None,
    images: ImageModel | None = None,
) -> DiveSummary:
    """Simulate a dive past `target` (a mesh file, or a Mesh already in the target frame) and
    write `out` (.mcap), its `.truth.npz` and its `.target.toml`; with `images`, the log holds
    the pings as FLS images too (hfrecon.sim.fls; the clouds stay byte for byte the same)."""
    from hfrecon.meshes import load_target

    params.check()
    paths = output_paths(Path(out))
    for path in paths:
        if path.exists() and not force:
            raise OutputError(f"{path} exists; pass --force to overwrite it")
    try:
        paths[0].parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise OutputError(f"{paths[0].parent}: cannot create folder ({e.strerror})") from None
    if isinstance(target, Mesh):
        local, source = target, "<mesh>"
    elif (named := named_target(target, params.length)) is not None:
        local, source = named, str(target)  # a primitive target of hfrecon.sim.targets
    else:
        local, source = load_target(target, params.length), str(target)
        if attribution is None and "flightgear" in source.lower():
            attribution = f"{FG_ATTRIBUTION}: {source.split('Aircraft/')[-1]}"
    p = params
    scene = build_scene(
        local,
        yaw_deg=p.target_yaw_deg,
        roll_deg=p.target_roll_deg,
        pitch_deg=p.target_pitch_deg,
        burial=p.burial,
        seabed=p.seabed,
        seabed_size=p.seabed_size,
        seabed_resolution=p.seabed_resolution,
        seabed_roughness=p.seabed_roughness,
        seed=p.seed,
    )
    true = vehicle_trajectory(scene, p)
    logged = drift(true, p, np.random.default_rng([p.seed, 1]))
    T_base_sonar = sonar_mount(p)
    surface, normals = sample_surface(
        scene.target_world,
        np.random.default_rng([p.seed, 3]),
        density=p.surface_density,
        count=p.surface_count,
    )
    tracker = SeenTracker(surface, p.seen_radius)
    mcap_meta = {"source_mesh": Path(source).name, "params": p.model_dump_json()}
    if attribution:
        mcap_meta["attribution"] = attribution
    # SIGTERM/SIGHUP unwind like Ctrl-C here, so no partial file outlives an interrupt
    with interrupts_remove_partials():
        counts = _stream(paths[0], scene, p, true, logged, T_base_sonar, tracker, mcap_meta, images)
        step = int(round(p.pose_rate / p.rate))
        frames = np.arange(0, len(true.stamps_ns), step)
        meta = {
            "source_mesh": source,
            "seed": p.seed,
            "command": command,
            "attribution": attribution or "",
            "params": p.model_dump(mode="json"),
        }
        Truth(
            target=scene.target_world,
            seabed=scene.seabed or Mesh(np.zeros((0, 3)), np.zeros((0, 3), np.int64)),
            surface_points=surface,
            surface_normals=normals,
            seen=tracker.seen,
            seen_radius=p.seen_radius,
            T_world_target=scene.T_world_target,
            target_size=scene.target_size,
            T_base_sensor=T_base_sonar,
            stamps_ns=true.stamps_ns[frames],
            T_world_base_true=true.T_world_base[frames],
            T_world_base_logged=logged[frames],
            meta=json.dumps(meta),
        ).save(paths[1])
        write_text(paths[2], target_toml_text(scene, p, Path(source).name))
    return DiveSummary(
        *paths,
        frames=len(frames),
        duration_s=float(true.stamps_ns[frames[-1]] - true.stamps_ns[0]) * 1e-9,
        points=counts[0],
        target_points=counts[1],
        outliers=counts[2],
        seen_fraction=float(tracker.seen.mean()),
    )


def _stream(
    path, scene, p, true, logged, T_base_sonar, tracker, mcap_meta, images=None
) -> tuple[int, int, int]:
    """Write every message in time order; returns (points, target points, outliers)."""
    sim = SonarSimulator(scene.target_world, scene.seabed, sonar_model(p))
    imager = None if images is None else FlsImager(sim, images)
    image_rng = np.random.default_rng([p.seed, 4])  # its own draws: the clouds do not move
    rng = np.random.default_rng([p.seed, 2])
    v_body, w_body = body_twist(true.stamps_ns, logged)
    step = int(round(p.pose_rate / p.rate))
    n_points = n_target = n_out = 0
    with DiveWriter(path, images=imager is not None) as w:
        w.add_metadata("hfrecon_sim", mcap_meta)
        w.write_static(int(true.stamps_ns[0]), T_base_sonar)
        for k, stamp in enumerate(true.stamps_ns.tolist()):
            w.write_pose(stamp, logged[k], v_body[k], w_body[k])
            if k % step:
                continue
            T_world_sensor = true.T_world_base[k] @ T_base_sonar
            ping = sim.ping(T_world_sensor, rng)
            w.write_cloud(stamp, ping.points, ping.intensity)
            if imager is not None:
                w.write_image(stamp, imager.ping(T_world_sensor, image_rng))
            on_target = ping.geometry == TARGET_ID
            hits = ping.true_points[on_target] @ T_world_sensor[:3, :3].T + T_world_sensor[:3, 3]
            tracker.add(hits)
            n_points += len(ping.points)
            n_target += int(on_target.sum())
            n_out += int(ping.outlier.sum())
    return n_points, n_target, n_out
