"""Incremental sparse Hilbert map (seed section 3.1): P_h(x) = sigmoid(w . phi(x)).

Per frame, the dataset is the hits (label 1) and free points sampled along each ray from the
sensor origin to `free_margin` short of the hit (label 0). Anchors sit on a lattice of spacing
`anchor_spacing`: a hit creates the anchor of its cell, a free sample creates one only where no
anchor is in the 27 cells around it (`sparse_free_anchors`), so anchors sit where data is and
memory grows with the explored volume. phi(x) holds the RBF kernel k(x, t) = exp(-1/2 d^T L^-1 d) of
the k nearest anchors t within 1.5 spacings of x; the weights are learned online by SGD on the
regularised logistic NLL. There is no global bias: new anchors start at w = 0 and a point with
no anchor in reach has w . phi = 0, so unexplored space is exactly P = 0.5.
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from hfrecon.errors import ConfigError, InputError
from hfrecon.mapping import _kernels as K
from hfrecon.mapping.anchors import AnchorStore
from hfrecon.types import GridSpec

if TYPE_CHECKING:
    from hfrecon.config import HilbertConfig

FORMAT = "hfrecon-hilbert/1"
_NORMS = {"none": 0, "sum": 1}
_QUERY_CHUNK = 1 << 20


@dataclass(frozen=True)
class UpdateStats:
    """What one update added: data points by label and new anchors."""

    hits: int
    free: int
    new_anchors: int


@dataclass(frozen=True)
class Params:
    """Hyper-parameters of a HilbertMap (plain values; HilbertConfig holds the defaults)."""

    length_scale: tuple[float, float, float]
    length_scale_full: tuple[tuple[float, ...], ...] | None
    neighbours: int
    neighbour_search: str
    anchor_spacing: float
    free_per_metre: float
    free_per_ray: int
    free_margin: float
    free_margin_range: float
    free_cone_deg: float
    free_window: float
    sparse_free_anchors: bool
    learning_rate: float
    preconditioner: str
    regulariser: str
    reg_lambda: float
    l1_ratio: float
    epochs: int
    minibatch: int
    feature_norm: str

    @classmethod
    def from_config(cls, cfg: HilbertConfig, **overrides: Any) -> Params:
        """From a HilbertConfig section, with keyword overrides (benchmarks, tests)."""
        values = {n: getattr(cfg, n) for n in cls.__dataclass_fields__}
        values.update(overrides)
        return cls.from_dict(values)

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> Params:
        """From plain values (tuples or lists), e.g. a saved map's JSON."""
        v = dict(values)
        if v.get("length_scale_full") is not None:
            v["length_scale_full"] = tuple(
                tuple(float(x) for x in r) for r in v["length_scale_full"]
            )
        v["length_scale"] = tuple(float(x) for x in v["length_scale"])
        for name in ("free_margin_range", "free_cone_deg"):
            v.setdefault(name, 0.0)  # maps saved before issue 16 sampled with neither
        return cls(**v)


def _length_scale_inverse(p: Params) -> np.ndarray:
    """M = L^-1 (3,3); L = diag(length_scale^2) or the full matrix (m^2), symmetric p.d."""
    if p.length_scale_full is not None:
        L = np.asarray(p.length_scale_full, dtype=np.float64)
        if L.shape != (3, 3) or not np.all(np.isfinite(L)) or not np.allclose(L, L.T):
            raise ConfigError("hilbert.length_scale_full: expected a symmetric 3x3 matrix (m^2)")
    else:
        ls = np.asarray(p.length_scale, dtype=np.float64)
        if ls.shape != (3,) or not np.all(ls > 0):
            raise ConfigError("hilbert.length_scale: expected three positive lengths in metres")
        L = np.diag(ls**2)
    if np.linalg.eigvalsh(L).min() <= 0:
        raise ConfigError("hilbert.length_scale_full: the matrix must be positive definite")
    return np.ascontiguousarray(np.linalg.inv(L))


def _check_params(p: Params) -> None:
    checks = [
        (p.neighbours >= 1, "neighbours must be >= 1"),
        (p.neighbour_search in ("hash", "kdtree"), "neighbour_search must be hash or kdtree"),
        (p.anchor_spacing > 0, "anchor_spacing must be > 0"),
        (p.free_per_metre >= 0 and p.free_per_ray >= 0, "free sample counts must be >= 0"),
        (p.free_margin >= 0 and p.free_window >= 0, "free_margin/free_window must be >= 0"),
        (p.free_margin_range >= 0, "free_margin_range must be >= 0"),
        (0 <= p.free_cone_deg < 45, "free_cone_deg must be in [0, 45)"),
        (p.learning_rate > 0, "learning_rate must be > 0"),
        (p.preconditioner in ("identity", "adagrad"), "preconditioner: identity or adagrad"),
        (p.regulariser in ("l2", "elastic_net"), "regulariser must be l2 or elastic_net"),
        (p.reg_lambda >= 0 and 0 <= p.l1_ratio <= 1, "reg_lambda >= 0, l1_ratio in [0, 1]"),
        (p.epochs >= 1 and p.minibatch >= 1, "epochs and minibatch must be >= 1"),
        (p.feature_norm in _NORMS, f"feature_norm must be one of {sorted(_NORMS)}"),
    ]
    for ok, msg in checks:
        if not ok:
            raise ConfigError(f"hilbert: {msg}")


def _as_points(points: Any, what: str) -> np.ndarray:
    """Validate an (N,3) finite float array at the boundary."""
    try:
        a = np.asarray(points, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"{what}: expected an (N, 3) array of numbers") from None
    if a.ndim != 2 or a.shape[1] != 3:
        raise InputError(f"{what}: expected shape (N, 3), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise InputError(f"{what}: contains NaN or inf; drop non-finite points first")
    return np.ascontiguousarray(a)


class HilbertMap:
    """Online sparse Hilbert occupancy map; see the module docstring for the model."""

    def __init__(self, params: Params, *, seed: int):
        self.params = params
        _check_params(self.params)
        self.seed = int(seed)
        self._M = _length_scale_inverse(self.params)
        self._norm = _NORMS[self.params.feature_norm]
        self._store = AnchorStore(self.params.anchor_spacing, self.params.neighbour_search)
        self._w = np.zeros(0)
        self._acc = np.zeros(0)
        self._grad = np.zeros(0)
        self._mark = np.zeros(0, dtype=np.bool_)
        self.frames = 0  # frames learned so far; seeds each frame's free-sample draw

    @classmethod
    def from_config(cls, cfg: HilbertConfig, *, seed: int) -> HilbertMap:
        """Build from a `HilbertConfig` section (or anything with the same fields)."""
        return cls(Params.from_config(cfg), seed=seed)

    # -- state ---------------------------------------------------------------------------
    @property
    def num_anchors(self) -> int:
        """Number of anchors (= weights)."""
        return self._store.size

    @property
    def nbytes(self) -> int:
        """Bytes of the map's state: look-up structure, anchors, weights, optimiser state."""
        n = self._store.size
        return self._store.nbytes() + 3 * 8 * n

    @property
    def weights(self) -> np.ndarray:
        """Weights (num_anchors,) float64 (a copy)."""
        return self._w[: self.num_anchors].copy()

    def anchor_positions(self) -> np.ndarray:
        """Anchor centres (num_anchors, 3) float64 in the world frame."""
        return self._store.centres()

    def _fit_arrays(self) -> None:
        n = self._store.size
        if self._w.size >= n:
            return
        cap = max(n, 2 * self._w.size, 4096)
        for name in ("_w", "_acc", "_grad"):
            old = getattr(self, name)
            new = np.zeros(cap)
            new[: old.size] = old
            setattr(self, name, new)
        self._mark = np.zeros(cap, dtype=np.bool_)

    # -- data ----------------------------------------------------------------------------
    def dataset(self, origin_world: Any, points_world: Any, frame_index: int):
        """One frame's training set: X (n,3) and labels y (n,) (hits 1, then free samples 0)."""
        o = np.asarray(origin_world, dtype=np.float64)
        if o.shape != (3,):
            raise InputError(f"origin_world: expected shape (3,), got {o.shape}")
        o = _as_points(o[None], "origin_world")
        P = _as_points(points_world, "points_world")
        limit = (K.MAX_CELL - 2) * self.params.anchor_spacing
        if np.abs(P).max(initial=0.0) > limit or np.abs(o).max() > limit:
            raise InputError(f"points_world: coordinates beyond +-{limit:.0f} m of the origin")
        span = (np.abs(P - o).max(initial=0.0) + 1.0) / self.params.anchor_spacing
        if span >= 2**19:
            raise InputError(f"points_world: a frame spans {span:.0f} cells; crop the far points")
        rng = np.random.default_rng([self.seed, frame_index])
        free = self._free_samples(o[0], P, rng)
        X = np.concatenate([P, free])
        y = np.concatenate([np.ones(len(P)), np.zeros(len(free))])
        return X, y

    def _free_samples(self, o: np.ndarray, P: np.ndarray, rng) -> np.ndarray:
        """Stratified free points on each ray in [hit - m - window, hit - m], m = free_margin +
        free_margin_range * range (hit noise grows with range); free_cone_deg: off-ray std."""
        p, d = self.params, P - o
        r = np.linalg.norm(d, axis=1)
        end = r - p.free_margin - p.free_margin_range * r
        start = np.maximum(end - p.free_window, 0.0) if p.free_window > 0 else np.zeros_like(r)
        length = np.where(end > 0, end - start, 0.0)
        if p.free_per_ray > 0:
            n = np.where(length > 0, p.free_per_ray, 0)
        else:
            n = np.floor(p.free_per_metre * length + rng.random(len(r))).astype(np.int64)
        total = int(n.sum())
        if total == 0:
            return np.zeros((0, 3))
        ray = np.repeat(np.arange(len(r)), n)
        first = np.cumsum(n) - n
        j = np.arange(total) - first[ray]
        t = start[ray] + (j + rng.random(total)) / n[ray] * length[ray]
        u = d[ray] / r[ray, None]
        if p.free_cone_deg > 0:  # drawn after t, so the default draws stay those of before
            u = u + np.deg2rad(p.free_cone_deg) * rng.standard_normal((total, 3))
            u /= np.linalg.norm(u, axis=1, keepdims=True)
        return o + u * t[:, None]

    # -- learning ------------------------------------------------------------------------
    def update(self, origin_world: Any, points_world: Any) -> UpdateStats:
        """Learn one frame: hits `points_world` (N,3) seen from `origin_world` (3,)."""
        X, y = self.dataset(origin_world, points_world, self.frames)
        new = self._insert(X, y)
        self._fit_arrays()
        self._learn(X, y, self.frames)
        self.frames += 1
        nh = int(y.sum())
        return UpdateStats(hits=nh, free=len(y) - nh, new_anchors=new)

    def update_batch(self, frames: Iterable[tuple[Any, Any]]) -> UpdateStats:
        """Learn several (origin (3,), points (N,3)) frames at once.

        The same per-frame datasets as frame-by-frame `update` calls, learned in the same order,
        but every anchor of the batch exists before the first SGD step (so early frames already
        train the weights of anchors that later frames create).
        """
        data = []
        for i, (o, P) in enumerate(frames):
            data.append(self.dataset(o, P, self.frames + i))
        new = sum(self._insert(X, y) for X, y in data)
        self._fit_arrays()
        for i, (X, y) in enumerate(data):
            self._learn(X, y, self.frames + i)
        self.frames += len(data)
        nh = int(sum(y.sum() for _, y in data))
        return UpdateStats(hits=nh, free=sum(len(y) for _, y in data) - nh, new_anchors=new)

    def _insert(self, X: np.ndarray, y: np.ndarray) -> int:
        """Anchors for a dataset: every hit's cell; free cells per `sparse_free_anchors`."""
        if not self.params.sparse_free_anchors:
            return self._store.insert(X)
        hit = y == 1.0
        return self._store.insert(X[hit]) + self._store.insert_sparse(X[~hit])

    def _learn(self, X: np.ndarray, y: np.ndarray, frame_index: int) -> None:
        p = self.params
        if len(X) == 0:
            return
        idx, val = self._store.features(X, self._M, p.neighbours, self._norm)
        rng = np.random.default_rng([self.seed, frame_index, 1])
        orders = np.stack([rng.permutation(len(X)) for _ in range(p.epochs)])
        K.sgd(
            idx,
            val,
            y,
            orders,
            self._w,
            self._acc,
            self._grad,
            self._mark,
            p.learning_rate,
            p.preconditioner == "adagrad",
            p.reg_lambda,
            p.l1_ratio if p.regulariser == "elastic_net" else 0.0,
            p.minibatch,
        )

    # -- queries -------------------------------------------------------------------------
    def query(self, points: Any) -> np.ndarray:
        """P(occupied) (M,) float64 in [0,1] at points (M,3); exactly 0.5 far from all anchors."""
        X = _as_points(points, "query points")
        self._fit_arrays()
        out = np.empty(len(X))
        for a in range(0, len(X), _QUERY_CHUNK):
            b = a + _QUERY_CHUNK
            out[a:b] = self._store.query(
                X[a:b], self._M, self.params.neighbours, self._norm, self._w
            )
        return out

    def query_grid(self, spec: GridSpec) -> np.ndarray:
        """P(occupied) at every cell centre of `spec`, (nx,ny,nz) float32.

        With neighbours >= 27 every anchor in reach contributes, so the grid is filled by
        splatting anchors (cost ~ anchors, not cells); otherwise cell by cell via `query`.
        """
        if self.params.neighbours < 27:
            return self.query(spec.centres()).astype(np.float32).reshape(spec.shape)
        st = self._store
        self._fit_arrays()
        return K.splat_grid(
            st.cells,
            st.size,
            st.spacing,
            self._w,
            self._M,
            st.cutoff**2,
            np.asarray(spec.origin, dtype=np.float64),
            float(spec.resolution),
            np.asarray(spec.shape, dtype=np.int64),
            self._norm,
        )

    # -- persistence ---------------------------------------------------------------------
    def save(self, path: str | Path) -> Path:
        """Write the state to an .npz (no pickle), atomically (hfrecon.atomic)."""
        path = Path(path)
        n = self.num_anchors
        state = {
            "format": np.array(FORMAT),
            "params": np.array(json.dumps(self.params.__dict__)),
            "seed": np.array(self.seed, dtype=np.int64),
            "frames": np.array(self.frames, dtype=np.int64),
            "anchor_cells": self._store.cells[:n].copy(),
            "weights": self._w[:n].copy(),
            "adagrad": self._acc[:n].copy(),
        }
        from hfrecon.atomic import atomic_open

        with atomic_open(path) as f:
            np.savez(f, **state)
        return path

    @classmethod
    def load(cls, path: str | Path) -> HilbertMap:
        """Read a state written by `save`; anything else is an InputError."""
        from hfrecon.npz import read_npz

        path = Path(path)
        return cls._from_state(path, read_npz(path, "Hilbert map state"))

    @classmethod
    def _from_state(cls, path: Path, s: dict[str, np.ndarray]) -> HilbertMap:
        need = {"format", "params", "seed", "frames", "anchor_cells", "weights", "adagrad"}
        if not need <= set(s) or str(s["format"]) != FORMAT:
            raise InputError(f"{path}: not a {FORMAT} state file (written by HilbertMap.save)")
        try:
            hm = cls(Params.from_dict(json.loads(str(s["params"]))), seed=int(s["seed"]))
        except (ValueError, TypeError, KeyError, ConfigError, AttributeError) as e:
            raise InputError(f"{path}: invalid map parameters ({e})") from None
        cells, w, acc = s["anchor_cells"], s["weights"], s["adagrad"]
        n = len(w)
        ok = (
            cells.ndim == 2
            and cells.shape == (n, 3)
            and cells.dtype.kind == "i"
            and w.shape == acc.shape == (n,)
            and np.all(np.isfinite(w))
            and np.all(np.isfinite(acc))
            and (n == 0 or np.abs(cells).max() <= K.MAX_CELL)
        )
        if not ok:
            raise InputError(f"{path}: inconsistent or corrupt anchor arrays")
        hm._store.insert_cells(cells)
        if hm._store.size != n or not np.array_equal(hm._store.cells[:n], cells):
            raise InputError(f"{path}: duplicate or corrupt anchor cells")
        hm._fit_arrays()
        hm._w[:n] = w
        hm._acc[:n] = acc
        hm.frames = int(s["frames"])
        return hm
