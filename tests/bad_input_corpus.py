"""The bad-input corpus: small generated inputs for every reader case of issue 14 (and the ones
that already worked), each with what `hfrecon process` (and `info`) must do with it.

    CASES[name].make(folder) -> the path to pass to hfrecon (written under folder)

Every input is generated at test time (a few KB each, deterministic). Run as a script to write
one case, e.g. the 5-million-point cloud used to measure peak memory:

    python3 tests/bad_input_corpus.py huge_cloud /tmp/huge.mcap --points 5000000
"""

from __future__ import annotations

import argparse
import shutil
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from bag_factory import write_bag  # noqa: E402
from mcap_factory import Ros2LogWriter, write_foxglove_log  # noqa: E402

S = 1_000_000_000
T0 = 1_700_000_000 * S
N_CLOUDS = 6
TARGET_TOML = "[target]\ncenter = [0.0, 0.0, 0.0]\nsize = [2.5, 2.5, 2.5]\n"
NAN, INF = float("nan"), float("inf")


def _T(x: float) -> np.ndarray:
    """T_map_base_link: the vehicle slides along x at y = -6 (the target sphere at the origin)."""
    T = np.eye(4)
    T[:3, 3] = [x, -6.0, 0.5]
    return T


def cloud(i: int, n: int = 120) -> np.ndarray:
    """Hits on the near side of a unit sphere at the origin, in the sensor frame of frame i."""
    d = np.random.default_rng(i).normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    d[:, 1] = -np.abs(d[:, 1])
    return (d - _T(-1.0 + 0.4 * i)[:3, 3]).astype(np.float32).astype(float)


def cloud_stamp(i: int) -> int:
    return T0 + (i + 1) * S // 5


def pose_stamps() -> list[int]:
    return [T0 + k * S // 10 for k in range(2 * N_CLOUDS + 4)]


def pose_x(stamp: int) -> float:
    return -1.0 + 0.4 * ((stamp - T0) / (S / 5) - 1)


def dive(
    path: Path,
    *,
    clouds: dict[int, np.ndarray] | None = None,
    extra_tf: Sequence[tuple[int, str, str]] = (),
    bad_pose: dict[int, tuple] | None = None,
    chain: tuple[str, ...] = ("map", "base_link"),
    chunk_size: int = 1 << 20,
    compression: str = "zstd",
    raw_clouds: dict[int, bytes] | None = None,
    layout: str = "xyz",
) -> Path:
    """A short side pass: /tf_static base_link -> sonar_link, /tf along `chain` (the last edge
    moves, the others are identity) at 10 Hz, /sonar/points at 5 Hz. clouds/raw_clouds replace
    cloud i; extra_tf adds (pose index, parent, child) identity edges on /tf; bad_pose replaces
    the translation and rotation of pose k."""
    clouds, bad_pose, raw_clouds = clouds or {}, bad_pose or {}, raw_clouds or {}
    with Ros2LogWriter(path, chunk_size=chunk_size, compression=compression) as w:
        w.write_tf(T0, [("base_link", "sonar_link", np.eye(4))], static=True)
        stamps = pose_stamps()
        ci = 0
        for k, s in enumerate(stamps):
            edges = [(a, b, np.eye(4)) for a, b in zip(chain[:-2], chain[1:-1], strict=True)]
            edges.append((chain[-2], chain[-1], _T(pose_x(s))))
            edges += [(p, c, np.eye(4)) for j, p, c in extra_tf if j == k]
            if k in bad_pose:
                w.write_raw("/tf", "tf2_msgs/msg/TFMessage", _tf_bytes(s, *bad_pose[k]), s)
            else:
                w.write_tf(s, edges)
            while ci < N_CLOUDS and cloud_stamp(ci) <= s:
                if ci in raw_clouds:
                    w.write_raw("/sonar/points", "sensor_msgs/msg/PointCloud2", raw_clouds[ci], s)
                else:
                    pts = clouds.get(ci, cloud(ci))
                    w.write_cloud("/sonar/points", cloud_stamp(ci), pts, layout=layout)
                ci += 1
    return path


def _tf_bytes(stamp: int, t: tuple, q: tuple) -> bytes:
    """A TFMessage map -> base_link with any (non-finite) values, serialised by rosbags."""
    from mcap_factory import _T as M
    from mcap_factory import TYPESTORE

    ts = M["geometry_msgs/msg/TransformStamped"](
        header=M["std_msgs/msg/Header"](
            stamp=M["builtin_interfaces/msg/Time"](sec=stamp // S, nanosec=stamp % S),
            frame_id="map",
        ),
        child_frame_id="base_link",
        transform=M["geometry_msgs/msg/Transform"](
            translation=M["geometry_msgs/msg/Vector3"](x=t[0], y=t[1], z=t[2]),
            rotation=M["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3]),
        ),
    )
    msg = M["tf2_msgs/msg/TFMessage"](transforms=[ts])
    return bytes(TYPESTORE.serialize_cdr(msg, "tf2_msgs/msg/TFMessage"))


def _bag(path: Path, kind: str, storage: str = "mcap") -> Path:
    clouds = [(cloud_stamp(i), cloud(i)) for i in range(N_CLOUDS)]
    poses = [(s, _T(pose_x(s))) for s in pose_stamps()]
    return write_bag(path, clouds, poses, kind=kind, storage=storage)


# ---- the cases' inputs ----


def _text(f: Path) -> Path:
    (p := f / "notes.mcap").write_text("these are my notes, not a log\n")
    return p


def _empty(f: Path) -> Path:
    (p := f / "empty.mcap").write_bytes(b"")
    return p


def _magic_only(f: Path) -> Path:
    (p := f / "magic.mcap").write_bytes(b"\x89MCAP0\r\n")
    return p


def _truncated(f: Path) -> Path:
    data = dive(f / "full.mcap", chunk_size=4000, compression="none").read_bytes()
    (p := f / "cut.mcap").write_bytes(data[: len(data) * 2 // 3])
    return p


def _flip(f: Path, compression: str, where: float, byte: int | None = None) -> Path:
    """One byte of the data section changed (xor 0x10) at a fraction of the file."""
    src = dive(f / "good.mcap", chunk_size=4000, compression=compression)
    data = bytearray(src.read_bytes())
    i = int(len(data) * where) if byte is None else byte
    data[i] ^= 0x10
    (p := f / "flipped.mcap").write_bytes(bytes(data))
    src.unlink()
    return p


def _crc(f: Path) -> Path:
    """A flipped bit inside a cloud's float data: only the chunk CRC can tell."""
    src = dive(f / "good.mcap", chunk_size=4000, compression="none")
    data = bytearray(src.read_bytes())
    needle = np.float32(cloud(2)[7, 0]).tobytes()  # x of point 7 of cloud 2
    i = bytes(data).index(needle)
    data[i + 2] ^= 0x10  # moves that point by centimetres: plausible, wrong
    (p := f / "crc.mcap").write_bytes(bytes(data))
    src.unlink()
    return p


def _garbage_chunk(f: Path) -> Path:
    src = dive(f / "good.mcap", chunk_size=4000, compression="none")
    data = bytearray(src.read_bytes())
    mid = len(data) // 3
    data[mid : mid + 64] = b"\xff" * 64
    (p := f / "garbage.mcap").write_bytes(bytes(data))
    src.unlink()
    return p


def _malformed_clouds(f: Path) -> Path:
    return dive(f / "malformed.mcap", raw_clouds={1: b"\0\1\0\0\5\0\0\0abc", 3: b"\0\1\0\0"})


def _malformed_images(f: Path) -> Path:
    """FLS pings (ProjectedSonarImage, issue 19) of the sphere, 5 m ahead of a fan that looks
    along +y; pings 1 and 3 cut short."""
    from test_fls import STORE, TYPE, encode

    az = np.radians(np.linspace(60, 120, 32))
    fan = np.stack([np.cos(az), np.sin(az), np.zeros_like(az)], 1)
    ranges = 1.0 + 0.05 * np.arange(200)
    px = np.random.default_rng(0).integers(0, 4, (200, 32)).astype(np.uint8)
    px[80:84] = 240  # the sphere's near side at 5 m
    schema = STORE.generate_msgdef(TYPE, ros_version=2)[0].encode()
    path = f / "fls_images.mcap"
    with Ros2LogWriter(path) as w:
        w.write_tf(T0, [("base_link", "sonar_link", np.eye(4))], static=True)
        ci = 0
        for s in pose_stamps():
            w.write_tf(s, [("map", "base_link", _T(pose_x(s)))])
            while ci < N_CLOUDS and cloud_stamp(ci) <= s:
                buf = encode(px, code=0, directions=fan, ranges=ranges,
                             stamp_ns=cloud_stamp(ci), frame_id="sonar_link")  # fmt: skip
                buf = buf[:-9] if ci in (1, 3) else buf
                w.write_raw("/sonar/image", TYPE, buf, s, schema_data=schema)
                ci += 1
    return path


def _all_malformed(f: Path) -> Path:
    return dive(f / "allbad.mcap", raw_clouds={i: b"\0\1\0\0\7" for i in range(N_CLOUDS)})


def _empty_clouds(f: Path) -> Path:
    return dive(f / "empty_clouds.mcap", clouds={i: np.empty((0, 3)) for i in range(N_CLOUDS)})


def _nonfinite_points(f: Path) -> Path:
    bad = cloud(2).copy()
    bad[:5, 0] = NAN
    bad[5:8, 1] = INF
    bad[8:10, 2] = -INF
    bad[10:12] = 1e300  # finite, but its square overflows
    return dive(f / "nonfinite.mcap", clouds={2: bad}, layout="xyz64")


def _cloud_bytes(stamp: int, data: bytes, n: int) -> bytes:
    """A PointCloud2 (x, y, z float32) holding any bytes as its data."""
    from mcap_factory import _T as M
    from mcap_factory import TYPESTORE

    msg = M["sensor_msgs/msg/PointCloud2"](
        header=M["std_msgs/msg/Header"](
            stamp=M["builtin_interfaces/msg/Time"](sec=stamp // S, nanosec=stamp % S),
            frame_id="sonar_link",
        ),
        height=1,
        width=n,
        fields=[
            M["sensor_msgs/msg/PointField"](name=a, offset=4 * i, datatype=7, count=1)
            for i, a in enumerate("xyz")
        ],
        is_bigendian=False,
        point_step=12,
        row_step=12 * n,
        data=np.frombuffer(data, dtype=np.uint8),
        is_dense=False,
    )
    return bytes(TYPESTORE.serialize_cdr(msg, "sensor_msgs/msg/PointCloud2"))


def _signalling_nans(f: Path) -> Path:
    """Garbage float bytes: signalling NaNs (whose cast raises FE_INVALID) among good points."""
    xyz = cloud(1).astype("<f4")
    raw = xyz.view("<u4").copy()
    raw[:4] = 0x7F800001  # sNaN bit patterns
    return dive(f / "snan.mcap", raw_clouds={1: _cloud_bytes(cloud_stamp(1), raw.tobytes(), 120)})


def _huge_cloud(f: Path, points: int = 200_000) -> Path:
    big = np.concatenate([cloud(3, n=points)])
    return dive(f / "huge.mcap", clouds={3: big})


def _tf_cycle(f: Path, chain: tuple[str, ...], extra: list[tuple[int, str, str]]) -> Path:
    return dive(f / "cycle.mcap", chain=chain, extra_tf=extra)


def _pure_cycle(f: Path) -> Path:
    p = f / "pure.mcap"
    with Ros2LogWriter(p) as w:
        for k in range(N_CLOUDS):
            s = cloud_stamp(k)
            w.write_tf(s, [("a", "b", np.eye(4)), ("b", "c", np.eye(4)), ("c", "a", np.eye(4))])
            w.write_cloud("/sonar/points", s, cloud(k), frame_id="a")
    return p


def _bad_pose(name: str, t: tuple, q: tuple, every: bool = False) -> Callable[[Path], Path]:
    def make(f: Path) -> Path:
        ks = range(len(pose_stamps())) if every else [5]
        return dive(f / f"{name}.mcap", bad_pose={k: (t, q) for k in ks})

    return make


def _folder(f: Path) -> Path:
    (p := f / "logs").mkdir()
    (p / "readme.txt").write_text("a folder of logs\n")
    return p


def _bag_missing_mcap(f: Path) -> Path:
    p = _bag(f / "bag_cut", "ros2")
    for m in p.glob("*.mcap"):
        m.unlink()
    return p


def _bag_bad_metadata(f: Path) -> Path:
    p = _bag(f / "bag_meta", "ros2")
    (p / "metadata.yaml").write_text("rosbag2_bagfile_information: [unclosed\n")
    return p


def _ros1_garbage(f: Path) -> Path:
    (p := f / "junk.bag").write_bytes(b"#ROSBAG V2.0\n" + bytes(range(256)) * 4)
    return p


def _ros1_truncated(f: Path) -> Path:
    data = _bag(f / "full.bag", "ros1").read_bytes()
    (p := f / "cut.bag").write_bytes(data[: len(data) // 2])
    return p


def _own_output(f: Path) -> Path:
    """hfrecon's own Foxglove MCAP output of a normal run."""
    from hfrecon.cli import run

    log = dive(f / "first.mcap")
    out = f / "first_run"
    code = run(["process", str(log), "--out", str(out), *preset_args(log), "--no-rerun"])
    assert code == 0, "the run that makes the own-output case failed"
    shutil.copy(out / "first.mcap", p := f / "own_output.mcap")
    shutil.rmtree(out)
    return p


def _foxglove(f: Path) -> Path:
    clouds = [(cloud_stamp(i), cloud(i)) for i in range(N_CLOUDS)]
    poses = [(s, _T(pose_x(s))) for s in pose_stamps()]
    return write_foxglove_log(f / "fox.mcap", clouds, poses)


def _no_clouds(f: Path) -> Path:
    p = f / "noclouds.mcap"
    with Ros2LogWriter(p) as w:
        w.write_tf(T0, [("map", "base_link", np.eye(4))])
    return p


def _no_poses(f: Path) -> Path:
    p = f / "noposes.mcap"
    with Ros2LogWriter(p) as w:
        w.write_cloud("/sonar/points", T0, cloud(0))
    return p


def _json_clouds(f: Path) -> Path:
    p = f / "json.mcap"
    with Ros2LogWriter(p) as w:
        w.write_tf(T0, [("map", "sonar_link", np.eye(4))], static=True)
        w.write_raw("/points", "sensor_msgs/msg/PointCloud2", b"{}", T0, message_encoding="json")
    return p


def _two_cloud_topics(f: Path) -> Path:
    p = f / "two.mcap"
    with Ros2LogWriter(p) as w:
        w.write_tf(T0, [("map", "sonar_link", np.eye(4))], static=True)
        w.write_cloud("/a/points", T0, cloud(0))
        w.write_cloud("/b/points", T0, cloud(1))
    return p


def _wrong_frame(f: Path) -> Path:
    p = f / "camera.mcap"
    with Ros2LogWriter(p) as w:
        for k in range(3):
            w.write_tf(T0 + k * S, [("map", "base_link", _T(0.0))])
            w.write_cloud("/sonar/points", T0 + k * S, cloud(k), frame_id="camera")
    return p


@dataclass(frozen=True)
class Case:
    """One input and what hfrecon must do with it. `message` is a regex looked for in the
    one-line error (code 1) or in the run's summary warnings (code 0); `info` the same for
    `hfrecon info` (None: not run), whose warnings go to stderr."""

    make: Callable[[Path], Path]
    code: int
    message: str
    info: tuple[int, str] | None = None
    sinks: bool = False  # also write the .rrd and .mcap (a NaN pose once crashed the MCAP sink)
    args: tuple[str, ...] = ()
    mid_run: bool = False  # the error comes while the log is read, after the folder is made
    does: str = ""  # the README's wording of what hfrecon does


CASES: dict[str, Case] = {
    "missing_file": Case(
        lambda f: f / "nope.mcap", 1, r"nope\.mcap: no such file", (1, "no such file"),
        does="error: no such file (what hfrecon reads is named)",
    ),
    "foreign_text_file": Case(
        _text, 1, "not an MCAP file or ROS bag", (1, "not an MCAP file"),
        does="error: not an MCAP file or ROS bag",
    ),
    "empty_file": Case(_empty, 1, "not an MCAP file", does="error: not an MCAP file or ROS bag"),
    "mcap_magic_only": Case(
        _magic_only, 1, "holds no readable messages", does="error: holds no readable messages"
    ),
    "truncated_mcap": Case(
        _truncated, 0, "stopped at byte", (0, "stopped at byte"),
        does="reads up to the damage; warning with the byte offset and last intact log time",
    ),
    "garbage_in_a_chunk": Case(
        _garbage_chunk, 0, "damaged MCAP chunk", (0, "damaged MCAP chunk"),
        does="the damaged chunk is skipped (CRC/inflate check); counted warning",
    ),
    "crc_mismatch_in_point_data": Case(
        _crc, 0, r"1 damaged MCAP chunk\(s\) skipped \(first: chunk at byte \d+: CRC",
        (0, "damaged MCAP chunk"),
        does="the chunk whose CRC fails is skipped, never used; counted warning",
    ),
    "flipped_byte_in_zstd_chunk": Case(
        lambda f: _flip(f, "zstd", 0.5), 0, "damaged MCAP chunk",
        does="the chunk that fails to inflate or its CRC is skipped; counted warning",
    ),
    "malformed_clouds": Case(
        _malformed_clouds, 0, r"2 malformed message\(s\) skipped",
        does="each malformed message is skipped; counted warning naming the first",
    ),
    "malformed_fls_images": Case(
        _malformed_images, 0, r"2 malformed message\(s\) skipped",
        does="FLS images: each malformed ping is skipped; counted warning naming the first",
    ),
    "all_clouds_malformed": Case(
        _all_malformed, 1, "no usable cloud on /sonar/points", mid_run=True,
        does="error: no usable cloud, with the counts",
    ),
    "empty_clouds_only": Case(
        _empty_clouds, 1, r"no usable cloud.*6 empty cloud\(s\) skipped", mid_run=True,
        does="error: no usable cloud, with the counts",
    ),
    "nonfinite_and_absurd_points": Case(
        _nonfinite_points, 0, r"12 non-finite point\(s\) dropped from 1 cloud",
        does="NaN/inf points and coordinates beyond 1e9 m dropped; counted warning",
    ),
    "signalling_nan_bytes": Case(
        _signalling_nans, 0, r"4 non-finite point\(s\) dropped from 1 cloud",
        does="garbage float bytes (signalling NaNs) read as NaN and dropped; counted warning",
    ),
    "huge_cloud": Case(
        _huge_cloud, 0, r"1 cloud\(s\) over input.max_points thinned evenly \(150000 point",
        args=("--set", "input.max_points=50000"),
        does="thinned evenly to `input.max_points` (default 250,000); counted warning",
    ),
    "tf_cycle_two_frames": Case(
        lambda f: _tf_cycle(f, ("map", "base_link"), [(4, "base_link", "map")]),
        1, r"TF cycle: map -> base_link -> map \(edge base_link -> map on /tf",
        (0, "TF cycle: map -> base_link -> map"), mid_run=True,
        does="error naming the cycle; `info` shows it and no fixed frame",
    ),
    "tf_cycle_three_frames": Case(
        lambda f: _tf_cycle(f, ("map", "odom", "base_link"), [(3, "base_link", "map")]),
        1, "TF cycle: map -> odom -> base_link -> map", (0, "TF cycle: map -> odom"),
        mid_run=True, does="error naming the cycle",
    ),
    "tf_pure_cycle": Case(
        _pure_cycle, 1, "TF cycle: a -> b -> c -> a", (0, "TF cycle"), mid_run=True,
        does="error naming the cycle",
    ),
    "nan_translation": Case(
        _bad_pose("nan_t", (NAN, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0)), 0,
        r"1 pose sample\(s\) with NaN/inf or absurd \(> 1e9 m\) values or a zero quaternion "
        "dropped", (0, "NaN/inf"),
        sinks=True, does="the pose sample is dropped (never identity); counted warning",
    ),
    "nan_quaternion": Case(
        _bad_pose("nan_q", (0.0, 0.0, 0.0), (NAN, 0.0, 0.0, 1.0)), 0,
        r"1 pose sample\(s\) with NaN/inf", does="the pose sample is dropped; counted warning",
    ),
    "zero_quaternion": Case(
        _bad_pose("zero_q", (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0)), 0,
        r"1 pose sample\(s\) with NaN/inf or absurd \(> 1e9 m\) values or a zero quaternion",
        does="the pose sample is dropped (as tf2 does); counted warning",
    ),
    "every_pose_nan": Case(
        _bad_pose("all_nan", (NAN, NAN, NAN), (0.0, 0.0, 0.0, 1.0), every=True), 1,
        r"could be posed.*16 pose sample\(s\) were NaN/inf", mid_run=True,
        does="error: no cloud could be posed, with the count of bad poses",
    ),
    "clouds_in_an_unconnected_frame": Case(
        _wrong_frame, 1, r"'camera' has no transform.*map->base_link", mid_run=True,
        does="error: no transform, with the TF edges seen",
    ),
    "no_point_cloud_topic": Case(
        _no_clouds, 1, "log has no point-cloud topic",
        does="error: no point-cloud topic, listing the log's topics"
    ),
    "no_poses": Case(
        _no_poses, 1, "log has no poses",
        does="error: no poses, naming the message types that give them",
    ),
    "unknown_encoding": Case(
        _json_clouds, 1, "message encoding 'json'",
        does="error: the topic's encoding and the encodings hfrecon reads"
    ),
    "two_cloud_topics": Case(
        _two_cloud_topics, 1, "several point-cloud topics.*--points-topic",
        (0, "several point-cloud topics"), does="error listing the topics and `--points-topic`",
    ),
    "a_folder_of_other_files": Case(
        _folder, 1, "is a folder without metadata.yaml, not a log", (1, "is a folder"),
        does="error: a folder that is no bag, and what to pass",
    ),
    "bag_folder_without_its_mcap": Case(
        _bag_missing_mcap, 1, "cannot read this ROS 2 bag folder", (1, "cannot read"),
        does="error: cannot read this ROS 2 bag folder (rosbags' reason)",
    ),
    "bag_folder_bad_metadata": Case(
        _bag_bad_metadata, 1, "cannot read this ROS 2 bag folder",
        does="error: cannot read this ROS 2 bag folder (rosbags' reason)"
    ),
    "ros1_bag_garbage": Case(
        _ros1_garbage, 1, "cannot read this ROS 1 bag", does="error: cannot read this ROS 1 bag"
    ),
    "ros1_bag_truncated": Case(
        _ros1_truncated, 1, "cannot read this ROS 1 bag",
        does="error: cannot read this ROS 1 bag (its index is cut off)"
    ),
    # inputs that work
    "ros2_bag_folder_mcap": Case(
        lambda f: _bag(f / "dive_bag", "ros2"), 0, "", (0, "/sonar/points"),
        does="read (rosbags): frames as from the MCAP",
    ),
    "ros2_bag_folder_sqlite3": Case(
        lambda f: _bag(f / "dive_db3", "ros2", "sqlite3"), 0, "", does="read (rosbags), as the MCAP"
    ),
    "ros1_bag": Case(
        lambda f: _bag(f / "dive.bag", "ros1"), 0, "", (0, "ros1"),
        does="read (rosbags), as the MCAP"
    ),
    "foxglove_log": Case(_foxglove, 0, "", (0, "foxglove.PointCloud"), does="read (protobuf)"),
    "hfrecon_own_output": Case(
        _own_output, 0, "", (0, "/hfrecon/measurements"),
        does="read without flags: its measurements topic, `map` as fixed frame",
    ),
}  # fmt: skip


def preset_args(path: Path) -> list[str]:
    """The target preset (written beside the input) as -p arguments."""
    preset = path.parent / "target.toml"
    preset.write_text(TARGET_TOML)
    return ["-p", str(preset)]


def main() -> None:
    ap = argparse.ArgumentParser(description="Write one case of the bad-input corpus.")
    ap.add_argument("case", choices=sorted(CASES))
    ap.add_argument("dest", type=Path, help="Folder (or, for huge_cloud, the .mcap) to write.")
    ap.add_argument("--points", type=int, default=5_000_000, help="huge_cloud: cloud size.")
    args = ap.parse_args()
    if args.case == "huge_cloud":
        args.dest.parent.mkdir(parents=True, exist_ok=True)
        path = _huge_cloud(args.dest.parent, args.points)
        path.rename(args.dest)
        print(args.dest)
        return
    args.dest.mkdir(parents=True, exist_ok=True)
    print(CASES[args.case].make(args.dest))


if __name__ == "__main__":
    main()
