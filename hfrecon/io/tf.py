"""A transform buffer: static and dynamic edges of a frame tree, looked up at a stamp.

`T_a_b` maps points in frame b into frame a. Each child frame has one parent. A dynamic edge is
interpolated between the two samples that bracket the stamp (linear translation, slerp
rotation) when they lie at most `max_gap_ns` apart; `prune` bounds the history, so memory does
not grow with the length of the log.

The buffer is a boundary: a sample with a non-finite (or absurd, beyond MAX_ABS_COORD)
translation, a non-finite rotation or a zero-norm quaternion is refused (`add` returns False,
the caller counts it), and an edge that would close a cycle raises `TfCycleError` naming the
cycle: a frame cannot have two positions in the world, and which edge is wrong cannot be told
from the log."""

from __future__ import annotations

import bisect
import enum
import math
from dataclasses import dataclass, field

import numpy as np

from hfrecon.errors import InputError

# coordinates beyond this are no measurement (1e6 km): a pose or point with one is refused, so
# that no square or product downstream overflows
MAX_ABS_COORD = 1e9


class TfCycleError(InputError):
    """An edge would close a cycle in the frame tree; `cycle` lists it, first frame repeated."""

    def __init__(self, cycle: list[str], where: str = "", why: str = ""):
        self.cycle = cycle
        super().__init__(f"{where}TF cycle: {' -> '.join(cycle)}{why}")


@dataclass(frozen=True)
class StampedTransform:
    """One edge sample: T_parent_child at stamp_ns (translation (3,), rotation xyzw (4,), as
    tuples or arrays of floats)."""

    stamp_ns: int
    parent: str
    child: str
    translation: tuple[float, ...] | np.ndarray
    rotation: tuple[float, ...] | np.ndarray


class Status(enum.Enum):
    """Whether a lookup can be answered now, may be answered later, or never."""

    READY = "ready"
    WAIT = "wait"  # the stamp is past the newest sample of some edge (or a frame is unknown yet)
    NEVER = "never"  # before the history, or across a gap longer than max_gap


def normalise_quat(q) -> tuple[float, float, float, float] | None:
    """Unit quaternion (x, y, z, w), or None for one that is no rotation (non-finite or of zero
    norm: tf2 refuses these too; an absent message field is the decoder's business)."""
    x, y, z, w = (float(v) for v in q)
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if not math.isfinite(n) or n < 1e-12:
        return None
    return (x / n, y / n, z / n, w / n)


def quat_matrix(q) -> np.ndarray:
    """(3, 3) rotation of a unit quaternion (x, y, z, w)."""
    return np.array(_rot_rows(*(float(v) for v in q)))


def _rot_rows(x: float, y: float, z: float, w: float) -> list[list[float]]:
    # plain floats: numpy scalar arithmetic costs ~10x more for a handful of products
    return [
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ]


def slerp(q0, q1, u: float) -> tuple[float, float, float, float]:
    """Spherical linear interpolation between unit quaternions, u in [0, 1], shortest arc."""
    q0 = [float(v) for v in q0]
    q1 = [float(v) for v in q1]
    dot = sum(a * b for a, b in zip(q0, q1, strict=True))
    if dot < 0.0:  # q and -q are the same rotation: take the short way round
        q1, dot = [-v for v in q1], -dot
    # angle between the unit 4-vectors, stable at every size (acos(dot) is not near 0)
    d = math.sqrt(sum((a - b) ** 2 for a, b in zip(q0, q1, strict=True)))
    p = math.sqrt(sum((a + b) ** 2 for a, b in zip(q0, q1, strict=True)))
    theta = 2.0 * math.atan2(d, p)
    if theta < 1e-9:  # identical to rounding: any blend is the same rotation
        q = [a + u * (b - a) for a, b in zip(q0, q1, strict=True)]
    else:
        s = math.sin(theta)
        a, b = math.sin((1 - u) * theta) / s, math.sin(u * theta) / s
        q = [a * p_ + b * r for p_, r in zip(q0, q1, strict=True)]
    n = math.sqrt(sum(v * v for v in q))
    return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)


def _matrix(t, q) -> np.ndarray:
    r = _rot_rows(*q)
    return np.array(
        [r[0] + [float(t[0])], r[1] + [float(t[1])], r[2] + [float(t[2])], [0.0, 0.0, 0.0, 1.0]]
    )


@dataclass
class _Edge:
    parent: str
    static: bool
    stamps: list[int] = field(default_factory=list)
    translations: list[tuple[float, ...]] = field(default_factory=list)
    rotations: list[tuple[float, ...]] = field(default_factory=list)
    matrix: np.ndarray | None = None  # a static edge's T_parent_child, built once

    def insert(self, stamp: int, t: tuple[float, ...], q: tuple[float, ...]) -> None:
        if self.static:
            self.stamps, self.translations, self.rotations = [stamp], [t], [q]
            self.matrix = _matrix(t, q)
            return
        if not self.stamps or stamp > self.stamps[-1]:
            self.stamps.append(stamp)
            self.translations.append(t)
            self.rotations.append(q)
            return
        i = bisect.bisect_left(self.stamps, stamp)
        if i < len(self.stamps) and self.stamps[i] == stamp:  # a re-sent sample replaces
            self.translations[i], self.rotations[i] = t, q
            return
        self.stamps.insert(i, stamp)
        self.translations.insert(i, t)
        self.rotations.insert(i, q)

    def status(self, stamp: int, max_gap: int) -> Status:
        if self.static:
            return Status.READY
        if not self.stamps or stamp > self.stamps[-1]:
            return Status.WAIT
        i = bisect.bisect_left(self.stamps, stamp)
        if self.stamps[i] == stamp:
            return Status.READY
        if i == 0 or self.stamps[i] - self.stamps[i - 1] > max_gap:
            return Status.NEVER
        return Status.READY

    def at(self, stamp: int) -> np.ndarray:
        if self.matrix is not None:  # a static edge
            return self.matrix
        i = bisect.bisect_left(self.stamps, stamp)
        if i == len(self.stamps) or (i == 0 and self.stamps[0] != stamp):
            raise KeyError(f"stamp {stamp} is outside the history of the edge to {self.parent}")
        if self.stamps[i] == stamp:
            return _matrix(self.translations[i], self.rotations[i])
        s0, s1 = self.stamps[i - 1], self.stamps[i]
        u = (stamp - s0) / (s1 - s0)
        ta, tb = self.translations[i - 1], self.translations[i]
        t = [a + u * (b - a) for a, b in zip(ta, tb, strict=True)]
        return _matrix(t, slerp(self.rotations[i - 1], self.rotations[i], u))

    def prune(self, horizon: int) -> None:
        # keep the newest sample at or before the horizon: it brackets stamps just after it
        i = bisect.bisect_right(self.stamps, horizon) - 1
        if i > 0:
            del self.stamps[:i], self.translations[:i], self.rotations[:i]


class TransformBuffer:
    """A frame tree of static and time-stamped dynamic edges."""

    def __init__(self, max_gap_ns: int = 1_000_000_000):
        self.max_gap_ns = int(max_gap_ns)
        self._edges: dict[str, _Edge] = {}  # child -> edge to its parent
        self._paths: dict[str, list[str]] = {}  # path_to_root cache, cleared when edges change
        self._chains: dict[tuple[str, str], tuple[list[str], list[str]] | None] = {}

    def add(self, tf: StampedTransform, static: bool = False) -> bool:
        """Insert one sample (a static one replaces the edge's single value); False when the
        sample is no pose (non-finite, zero-norm quaternion) and was left out. Raises
        TfCycleError when the edge would close a cycle."""
        t = tuple(float(v) for v in tf.translation)
        q = normalise_quat(tf.rotation)
        lim = MAX_ABS_COORD
        if q is None or not (-lim <= t[0] <= lim and -lim <= t[1] <= lim and -lim <= t[2] <= lim):
            return False  # NaN fails every comparison
        edge = self._edges.get(tf.child)
        if edge is None or edge.parent != tf.parent or edge.static != static:
            if edge is None or edge.parent != tf.parent:  # the tree changes shape: check it
                self._check_acyclic(tf.parent, tf.child)
            edge = self._edges[tf.child] = _Edge(tf.parent, static)  # re-parented: new history
            self._paths.clear()
            self._chains.clear()
        edge.insert(int(tf.stamp_ns), t, q)
        return True

    def _check_acyclic(self, parent: str, child: str) -> None:
        up = [parent]
        while up[-1] != child and (p := self.parent(up[-1])) is not None and p not in up:
            up.append(p)
        if up[-1] == child:  # child is an ancestor of parent (or the parent itself)
            raise TfCycleError([*reversed(up), child])

    def is_world_root(self, frame: str, moving: bool) -> bool:
        """Whether frame is a root that some edge hangs from (a dynamic one when poses move)."""
        if self.parent(frame) is not None:
            return False
        return any(e.parent == frame and not (moving and e.static) for e in self._edges.values())

    def parent(self, frame: str) -> str | None:
        """The frame's parent, or None for a root or an unknown frame."""
        edge = self._edges.get(frame)
        return edge.parent if edge else None

    def path_to_root(self, frame: str) -> list[str]:
        """[frame, parent, grandparent, ..., root]."""
        cached = self._paths.get(frame)
        if cached is not None:
            return cached
        path = [frame]
        while (p := self.parent(path[-1])) is not None and p not in path:
            path.append(p)
        self._paths[frame] = path
        return path

    def root(self, frame: str) -> str:
        """The root of the tree that holds frame."""
        return self.path_to_root(frame)[-1]

    def static_root(self, frame: str) -> str:
        """The highest frame reached from frame through static edges only (the rigid body)."""
        while (e := self._edges.get(frame)) is not None and e.static:
            frame = e.parent
        return frame

    def has_dynamic_edge(self, path: list[str]) -> bool:
        """Whether any edge along a path_to_root() result is dynamic."""
        return any(not self._edges[c].static for c in path[:-1])

    def edges(self) -> list[tuple[str, str, bool]]:
        """All edges as (parent, child, static), sorted."""
        return sorted((e.parent, c, e.static) for c, e in self._edges.items())

    def _chain(self, target: str, source: str) -> tuple[list[str], list[str]] | None:
        """Children along source -> common ancestor and target -> common ancestor (cached)."""
        key = (target, source)
        if key in self._chains:
            return self._chains[key]
        up_s = self.path_to_root(source)
        up_t = self.path_to_root(target)
        on_t = set(up_t)
        common = next((f for f in up_s if f in on_t), None)
        chain = None
        if common is not None:
            chain = up_s[: up_s.index(common)], up_t[: up_t.index(common)]
        self._chains[key] = chain
        return chain

    def status(self, target: str, source: str, stamp_ns: int) -> Status:
        """Whether lookup(target, source, stamp_ns) can be answered."""
        chain = self._chain(target, source)
        if chain is None:
            return Status.WAIT
        worst = Status.READY
        for child in chain[0] + chain[1]:
            s = self._edges[child].status(stamp_ns, self.max_gap_ns)
            if s is Status.NEVER:
                return s
            if s is Status.WAIT:
                worst = s
        return worst

    def lookup(self, target: str, source: str, stamp_ns: int) -> np.ndarray:
        """T_target_source (4, 4) at stamp_ns; call status() first, it must be READY."""
        chain = self._chain(target, source)
        if chain is None:
            raise KeyError(f"no transform chain from {source!r} to {target!r}")
        up_s, up_t = chain
        T_common_source = self._compose(up_s, stamp_ns)
        if not up_t:
            return T_common_source
        T_common_target = self._compose(up_t, stamp_ns)
        R, t = T_common_target[:3, :3], T_common_target[:3, 3]
        T_target_common = np.eye(4)
        T_target_common[:3, :3] = R.T
        T_target_common[:3, 3] = -R.T @ t
        return T_target_common @ T_common_source

    def _compose(self, children: list[str], stamp_ns: int) -> np.ndarray:
        """T_top_bottom along children (bottom first) of one path."""
        T = None
        for child in reversed(children):
            M = self._edges[child].at(stamp_ns)
            T = M if T is None else T @ M
        if T is None:
            return np.eye(4)
        return T.copy() if len(children) == 1 else T  # never hand out a cached static matrix

    def prune(self, horizon_ns: int) -> None:
        """Forget dynamic samples no lookup at or after horizon_ns needs."""
        for edge in self._edges.values():
            if not edge.static:
                edge.prune(int(horizon_ns))

    def world_frame(self, frame: str, moving: bool) -> str | None:
        """The fixed frame for clouds in `frame`: the root of its tree, or None while the tree
        does not reach a world yet. When poses move (`moving`), the world lies above a dynamic
        edge: a root reached through static edges only is the vehicle itself, whose /tf or pose
        topic has not arrived yet. A cloud in the root frame itself is in the world."""
        path = self.path_to_root(frame)
        if len(path) == 1:
            return frame if self.is_world_root(frame, moving) else None
        if moving and not self.has_dynamic_edge(path):
            return None
        return path[-1]

    def num_samples(self) -> int:
        """Total samples held (for memory checks)."""
        return sum(len(e.stamps) for e in self._edges.values())
