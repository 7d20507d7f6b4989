"""Write a simulated dive as a real ROS 2 vehicle logs it: MCAP (ros2 profile, CDR, zstd chunks)
with `/sonar/points` (sensor_msgs/msg/PointCloud2 in `sonar_link`, x y z intensity float32),
`/tf` (map -> base_link), `/tf_static` (base_link -> sonar_link, transient local) and `/odom`
(nav_msgs/msg/Odometry); with images, `/sonar/image` too (marine_acoustic_msgs/msg/
ProjectedSonarImage in `sonar_link`, its definition from hfrecon/msgdefs). Every message's log
time equals its header stamp."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from hfrecon.atomic import begin_partial, commit_partial, discard_partial
from hfrecon.errors import OutputError

POINTS_TOPIC, TF_TOPIC, TF_STATIC_TOPIC, ODOM_TOPIC = "/sonar/points", "/tf", "/tf_static", "/odom"
IMAGE_TOPIC = "/sonar/image"
# numpy pixel type -> SonarImageData.DTYPE_* (hfrecon/msgdefs/marine_acoustic_msgs)
_DTYPE_CODES = {"uint8": 0, "uint16": 2, "float32": 8}
WORLD_FRAME, BASE_FRAME, SONAR_FRAME = "map", "base_link", "sonar_link"

# what `ros2 bag record` stores for a latched (transient local) publisher and a default one
_QOS_STATIC = (
    "- history: 1\n  depth: 1\n  reliability: 1\n  durability: 1\n"
    "  deadline:\n    sec: 2147483647\n    nsec: 4294967295\n"
    "  lifespan:\n    sec: 2147483647\n    nsec: 4294967295\n  liveliness: 1\n"
    "  liveliness_lease_duration:\n    sec: 2147483647\n    nsec: 4294967295\n"
    "  avoid_ros_namespace_conventions: false"
)
_QOS_DEFAULT = _QOS_STATIC.replace("durability: 1", "durability: 2")


def _typestore():
    from rosbags.typesys import Stores, get_typestore

    from hfrecon import msgdefs

    store = get_typestore(Stores.ROS2_HUMBLE)
    msgdefs.register(store)
    return store


class DiveWriter:
    """Streams one dive into an MCAP file under its partial name (hfrecon.atomic), renamed
    over the final name on close; the caller holds `interrupts_remove_partials()` around it."""

    def __init__(self, path: str | Path, *, images: bool = False):
        from mcap.writer import CompressionType, Writer

        self.path = Path(path)
        try:
            self._fh = open(begin_partial(self.path), "wb")  # noqa: SIM115 (closed in close/abort)
        except OSError as e:
            discard_partial(self.path)
            raise OutputError(f"{path}: cannot write ({e.strerror})") from None
        self.ts = _typestore()
        self.T = self.ts.types
        self._w = Writer(self._fh, chunk_size=1024 * 1024, compression=CompressionType.ZSTD)
        self._w.start(profile="ros2", library="hfrecon-sim")
        self._channels: dict[str, tuple[int, str]] = {}
        self._schemas: dict[str, int] = {}
        for topic, typename, qos in (
            (TF_STATIC_TOPIC, "tf2_msgs/msg/TFMessage", _QOS_STATIC),
            (TF_TOPIC, "tf2_msgs/msg/TFMessage", _QOS_DEFAULT),
            (ODOM_TOPIC, "nav_msgs/msg/Odometry", _QOS_DEFAULT),
            (POINTS_TOPIC, "sensor_msgs/msg/PointCloud2", _QOS_DEFAULT),
        ):
            self._channel(topic, typename, qos)
        if images:
            self._channel(IMAGE_TOPIC, "marine_acoustic_msgs/msg/ProjectedSonarImage", _QOS_DEFAULT)
        self._seq: dict[str, int] = {}

    def _channel(self, topic: str, typename: str, qos: str) -> None:
        schemas = self._schemas
        if typename not in schemas:
            text, _ = self.ts.generate_msgdef(typename, ros_version=2)
            schemas[typename] = self._w.register_schema(typename, "ros2msg", text.encode())
        cid = self._w.register_channel(
            topic, "cdr", schemas[typename], {"offered_qos_profiles": qos}
        )
        self._channels[topic] = (cid, typename)

    def _write(self, topic: str, msg, stamp_ns: int) -> None:
        cid, typename = self._channels[topic]
        seq = self._seq.get(topic, 0)
        self._seq[topic] = seq + 1
        data = bytes(self.ts.serialize_cdr(msg, typename))
        self._w.add_message(cid, log_time=stamp_ns, data=data, publish_time=stamp_ns, sequence=seq)

    def _header(self, stamp_ns: int, frame_id: str):
        T = self.T
        sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
        return T["std_msgs/msg/Header"](T["builtin_interfaces/msg/Time"](sec, nsec), frame_id)

    def _transform(self, stamp_ns: int, parent: str, child: str, T_parent_child: np.ndarray):
        T = self.T
        q = Rotation.from_matrix(T_parent_child[:3, :3]).as_quat()
        t = T_parent_child[:3, 3]
        return T["geometry_msgs/msg/TransformStamped"](
            self._header(stamp_ns, parent),
            child,
            T["geometry_msgs/msg/Transform"](
                T["geometry_msgs/msg/Vector3"](*map(float, t)),
                T["geometry_msgs/msg/Quaternion"](*map(float, q)),
            ),
        )

    def write_static(self, stamp_ns: int, T_base_sonar: np.ndarray) -> None:
        """The mount of the sonar on the vehicle, once, on /tf_static."""
        tf = self._transform(stamp_ns, BASE_FRAME, SONAR_FRAME, T_base_sonar)
        self._write(TF_STATIC_TOPIC, self.T["tf2_msgs/msg/TFMessage"]([tf]), stamp_ns)

    def write_pose(
        self, stamp_ns: int, T_world_base: np.ndarray, v_body: np.ndarray, w_body: np.ndarray
    ) -> None:
        """The navigation solution: /tf map -> base_link and /odom (twist in base_link)."""
        T = self.T
        tf = self._transform(stamp_ns, WORLD_FRAME, BASE_FRAME, T_world_base)
        self._write(TF_TOPIC, T["tf2_msgs/msg/TFMessage"]([tf]), stamp_ns)
        tr = tf.transform
        pose = T["geometry_msgs/msg/Pose"](
            T["geometry_msgs/msg/Point"](tr.translation.x, tr.translation.y, tr.translation.z),
            tr.rotation,
        )
        cov = np.zeros(36)
        twist = T["geometry_msgs/msg/Twist"](
            T["geometry_msgs/msg/Vector3"](*map(float, v_body)),
            T["geometry_msgs/msg/Vector3"](*map(float, w_body)),
        )
        odom = T["nav_msgs/msg/Odometry"](
            self._header(stamp_ns, WORLD_FRAME),
            BASE_FRAME,
            T["geometry_msgs/msg/PoseWithCovariance"](pose, cov),
            T["geometry_msgs/msg/TwistWithCovariance"](twist, cov.copy()),
        )
        self._write(ODOM_TOPIC, odom, stamp_ns)

    def write_cloud(self, stamp_ns: int, points: np.ndarray, intensity: np.ndarray) -> None:
        """One sonar frame: (N, 3) points in sonar_link and (N,) intensity, as float32 x y z i."""
        T = self.T
        rec = np.empty(len(points), dtype=[(c, "<f4") for c in ("x", "y", "z", "intensity")])
        for i, c in enumerate("xyz"):
            rec[c] = points[:, i]
        rec["intensity"] = intensity
        fields = [
            T["sensor_msgs/msg/PointField"](name, 4 * i, 7, 1)  # 7 = FLOAT32
            for i, name in enumerate(("x", "y", "z", "intensity"))
        ]
        msg = T["sensor_msgs/msg/PointCloud2"](
            self._header(stamp_ns, SONAR_FRAME),
            1,
            len(points),
            fields,
            False,
            16,
            16 * len(points),
            np.frombuffer(rec.tobytes(), np.uint8),
            True,
        )
        self._write(POINTS_TOPIC, msg, stamp_ns)

    def write_image(self, stamp_ns: int, image) -> None:
        """One FLS ping (an `hfrecon.sim.fls.Image`) as a ProjectedSonarImage in sonar_link."""
        T = self.T
        px = np.ascontiguousarray(image.pixels)
        ping = T["marine_acoustic_msgs/msg/PingInfo"](
            900e3, 1500.0, image.tx_beamwidths.astype(np.float32),
            image.rx_beamwidths.astype(np.float32),
        )  # fmt: skip
        data = T["marine_acoustic_msgs/msg/SonarImageData"](
            px.dtype.byteorder == ">",
            _DTYPE_CODES[px.dtype.name],
            px.shape[1],
            np.frombuffer(px.tobytes(), np.uint8),
        )
        vec = T["geometry_msgs/msg/Vector3"]
        msg = T["marine_acoustic_msgs/msg/ProjectedSonarImage"](
            self._header(stamp_ns, SONAR_FRAME),
            ping,
            [vec(*map(float, d)) for d in image.directions],
            image.ranges.astype(np.float32),
            data,
        )
        self._write(IMAGE_TOPIC, msg, stamp_ns)

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """An MCAP metadata record (e.g. how the dive was made)."""
        self._w.add_metadata(name, data)

    def close(self) -> None:
        """Finish the file and move it into place."""
        self._w.finish()
        self._fh.close()
        commit_partial(self.path)

    def abort(self) -> None:
        """Drop the partial file."""
        self._fh.close()
        discard_partial(self.path)

    def __enter__(self) -> DiveWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()
