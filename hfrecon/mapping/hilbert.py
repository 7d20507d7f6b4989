"""Incremental sparse Hilbert map (seed section 3.1): P_h(x) = sigmoid(w . phi(x)).

Per frame, the dataset is the hits (label 1) and free points sampled along each ray from the
sensor origin to `free_margin` short of the hit (label 0). Anchors sit on a lattice of spacing
`anchor_spacing`: a hit creates the anchor of its cell, a free sample creates one only where no
anchor is in the 27 cells around it (`sparse_free_anchors`), so anchors sit where data is and
memory grows with the explored volume. phi(x) holds the RBF kernel k(x, t) = exp(-1/2 d^T L^-1 d) of
the k nearest anchors t within 1.5 spacings of x; the weights are learned online by SGD on the
regularised logistic NLL (or a diagonal-Laplace posterior: `optimiser`, _bayes.py). No global
bias: new anchors start at w = 0, so unexplored space is exactly P = 0.5.
"""

from __future__ import annotations

import copy
import json
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from hfrecon.errors import ConfigError, InputError
from hfrecon.mapping import _bayes as B
from hfrecon.mapping import _kernels as K
from hfrecon.mapping import _learn as L
from hfrecon.mapping import _splat as S
from hfrecon.mapping import params as PM
from hfrecon.mapping._perm import permutations, reseed
from hfrecon.mapping.anchors import AnchorStore
from hfrecon.mapping.hit_gate import HitGate
from hfrecon.mapping.hit_ratio import HitRatio
from hfrecon.mapping.hit_support import HitSupport
from hfrecon.mapping.params import NORMS, Params, as_points, as_weights, check_params
from hfrecon.mapping.seabed_free import SeabedFree
from hfrecon.mapping.seabed_hits import SeabedHits
from hfrecon.types import FreeRays, GridSpec

if TYPE_CHECKING:
    from hfrecon.config import HilbertConfig

__all__ = ["HilbertMap", "Params", "UpdateStats"]

FORMAT = "hfrecon-hilbert/1"
_QUERY_CHUNK = 1 << 20
_NO_WEIGHTS = np.zeros(0)  # sgd's "every sample weight 1" (the unweighted steps, unchanged)


@dataclass(frozen=True)
class UpdateStats:
    """What one update added: data points by label and new anchors."""

    hits: int
    free: int
    new_anchors: int


class HilbertMap:
    """Online sparse Hilbert occupancy map; see the module docstring for the model."""

    def __init__(self, params: Params, *, seed: int, seabed_hits: bool = False):
        self.params = params
        check_params(self.params)
        self.seed = int(seed)
        self._M = PM.length_scale_inverse(self.params)
        self._norm = NORMS[self.params.feature_norm]
        p = self.params
        self._readout = (p.anchor_prior, p.weak_band if p.readout == "evidence" else 0.0)
        self._scale = 1.0 / p.temperature  # the readout of the weights w / T (1: w itself)
        self._store = AnchorStore(self.params.anchor_spacing, self.params.neighbour_search)
        self._w, self._acc, self._grad, self._prec = (np.zeros(0) for _ in range(4))
        self._mark = np.zeros(0, dtype=np.bool_)
        self._seabed = SeabedFree.from_params(p)
        self.seabed_hits = SeabedHits() if seabed_hits else None  # mirror.seabed_source "hits"
        self._gate = HitGate(p.hit_gate, p.anchor_spacing)  # count-gated hits: hit_gate.py
        self._ratio = HitRatio.from_params(p)  # hits gated by their cell's passes: hit_ratio.py
        self._support = HitSupport.from_params(p)  # by the hits around them: hit_support.py
        self.frames = 0  # frames learned so far; seeds each frame's free-sample draw
        # default_rng([seed, frame, ...])'s states set on two generators (_perm.reseed): the
        # frame's free samples' (drawn from to the dataset's end), the seabed's and learning's
        self._rng = tuple(np.random.Generator(np.random.PCG64(0)) for _ in range(2))

    @classmethod
    def from_config(cls, cfg: HilbertConfig, *, seed: int, seabed_hits: bool = False) -> HilbertMap:
        """Build from a `HilbertConfig` section (or anything with the same fields)."""
        return cls(Params.from_config(cfg), seed=seed, seabed_hits=seabed_hits)

    # -- state ---------------------------------------------------------------------------
    @property
    def num_anchors(self) -> int:
        """Number of anchors (= weights)."""
        return self._store.size

    @property
    def nbytes(self) -> int:
        """Bytes of the map's state: look-up structure, anchors, weights, optimiser state."""
        n = self._store.size
        return self._store.nbytes() + (3 + (self.params.optimiser != "sgd")) * 8 * n

    @property
    def weights(self) -> np.ndarray:
        """Weights (num_anchors,) float64 (a copy); the posterior means for "bayes*"."""
        return self._w[: self.num_anchors].copy()

    def anchor_positions(self) -> np.ndarray:
        """Anchor centres (num_anchors, 3) float64 in the world frame."""
        return self._store.centres()

    def _fit_arrays(self) -> None:
        n = self._store.size
        if self._w.size >= n:
            return
        cap = max(n, 2 * self._w.size, 4096)
        for name in ("_w", "_acc", "_grad", "_prec"):  # _prec: the "bayes" optimiser's
            old = getattr(self, name)
            new = np.zeros(cap)
            new[: old.size] = old
            setattr(self, name, new)
        self._mark = np.zeros(cap, dtype=np.bool_)

    # -- data ----------------------------------------------------------------------------
    def dataset(self, origin_world: Any, points_world: Any, frame_index: int):
        """One frame's training set: X (n,3) and labels y (n,) (hits 1, then free samples 0)."""
        return self.weighted_dataset(origin_world, points_world, frame_index, None)[:2]

    def weighted_dataset(
        self,
        origin_world: Any,
        points_world: Any,
        frame_index: int,
        weights: Any,
        free: FreeRays | None = None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """`dataset` plus per-sample step weights (n,): a free sample takes its ray's hit's
        weight; None when `weights` and `free` are None (every step unweighted). `free`: rays
        without a hit (world-frame ends): free samples only, drawn after the hits' (issue 19)."""
        o = np.asarray(origin_world, dtype=np.float64)
        if o.shape != (3,):
            raise InputError(f"origin_world: expected shape (3,), got {o.shape}")
        o = as_points(o[None], "origin_world")
        P = as_points(points_world, "points_world")
        limit = (K.MAX_CELL - 2) * self.params.anchor_spacing
        if np.abs(P).max(initial=0.0) > limit or np.abs(o).max() > limit:
            raise InputError(f"points_world: coordinates beyond +-{limit:.0f} m of the origin")
        span = (np.abs(P - o).max(initial=0.0) + 1.0) / self.params.anchor_spacing
        if span >= 2**19:
            raise InputError(f"points_world: a frame spans {span:.0f} cells; crop the far points")
        w = None if weights is None else as_weights(weights, len(P))
        rng = reseed(self._rng[0], [self.seed, frame_index])  # default_rng([seed, frame])
        free_pts, ray = self._free_samples(o[0], P, rng)
        X = np.concatenate([P, free_pts])
        y = np.concatenate([np.ones(len(P)), np.zeros(len(free_pts))])
        sw = None if w is None else np.concatenate([w, w[ray]])
        sw = self._gate.scale(P, sw, len(y))
        X, y, sw = self._ratio.apply(o[0], P, X, y, self._support.scale(P, sw, len(y)), w)
        if self.seabed_hits is not None:  # the mirror's seabed height (mirror.seabed_source)
            self.seabed_hits.observe(P)
        if self._seabed.enabled:  # free below (and above) the seabed: seabed_free.py
            self._seabed.observe(P)
            sb, hit = self._seabed.samples(P, reseed(self._rng[1], [self.seed, frame_index, 2]), o)
            X, y = np.concatenate([X, sb]), np.concatenate([y, np.zeros(len(sb))])
            sbw = np.ones(len(sb)) if w is None else w[hit]  # (a gate's sw without weights too)
            sw = sw if sw is None else np.concatenate([sw, sbw])
        if free is None:
            return X, y, sw
        ends = as_points(free.ends, "free.ends")
        fw = as_weights(free.weights, len(ends))
        span = (np.abs(ends - o).max(initial=0.0) + 1.0) / self.params.anchor_spacing
        if np.abs(ends).max(initial=0.0) > limit or span >= 2**19:
            raise InputError(f"free.ends: beyond +-{limit:.0f} m or too far from the origin")
        extra, ray2 = self._free_ray_samples(o[0], free, rng)
        sw = np.ones(len(y)) if sw is None else sw
        X, y = np.concatenate([X, extra]), np.concatenate([y, np.zeros(len(extra))])
        return X, y, np.concatenate([sw, fw[ray2]])

    def _free_samples(self, o: np.ndarray, P: np.ndarray, rng) -> tuple[np.ndarray, np.ndarray]:
        """Stratified free points on each ray in [hit - m - window, hit - m], m = free_margin +
        free_margin_range * range (hit noise grows with range); free_cone_deg: off-ray std.
        Returns the points (n,3) and the index of each one's ray (n,)."""
        p, d = self.params, P - o
        r = np.linalg.norm(d, axis=1)
        end = r - p.free_margin - p.free_margin_range * r
        start = np.maximum(end - p.free_window, 0.0) if p.free_window > 0 else np.zeros_like(r)
        length = np.where(end > 0, end - start, 0.0)
        return self._along(o, d, r, start, length, rng)

    def _free_ray_samples(self, o: np.ndarray, free: FreeRays, rng):
        """Free points on all of each free-only ray, `free.starts` (0: the sensor) to its end."""
        d = as_points(free.ends, "free.ends") - o
        r = np.linalg.norm(d, axis=1)
        s0 = np.zeros_like(r) if free.starts is None else np.asarray(free.starts, np.float64)
        if s0.shape != r.shape or not np.all(np.isfinite(s0)):
            raise InputError(f"free.starts: expected {len(r)} finite distances")
        start = np.clip(s0, 0.0, r)
        return self._along(o, d, r, start, r - start, rng)

    def _along(self, o, d, r, start, length, rng) -> tuple[np.ndarray, np.ndarray]:
        """Stratified points on [start, start + length] of each ray o + d / r * t."""
        p = self.params
        if p.free_per_ray > 0:
            n = np.where(length > 0, p.free_per_ray, 0)
        else:
            n = np.floor(p.free_per_metre * length + rng.random(len(r))).astype(np.int64)
        total = int(n.sum())
        if total == 0:
            return np.zeros((0, 3)), np.zeros(0, dtype=np.int64)
        draws = rng.random(total)
        if p.free_cone_deg <= 0:  # the same bits as below, without the (total,) temporaries
            return L.along_rays(o, d, r, start, length, n.astype(np.int64), draws)
        ray = np.repeat(np.arange(len(r)), n)
        first = np.cumsum(n) - n
        j = np.arange(total) - first[ray]
        t = start[ray] + (j + draws) / n[ray] * length[ray]
        u = d[ray] / r[ray, None]
        # the cone's draws come after t's, so the default draws stay those of before
        u = u + np.deg2rad(p.free_cone_deg) * rng.standard_normal((total, 3))
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        return o + u * t[:, None], ray

    # -- learning ------------------------------------------------------------------------
    def update(
        self, origin_world: Any, points_world: Any, *, weights: Any = None, free: Any = None
    ) -> UpdateStats:
        """Learn one frame: hits `points_world` (N,3) seen from `origin_world` (3,).

        `weights` (N,) in (0, 1] scales each hit's SGD gradient and its ray's free samples'
        (e.g. 1/N for N points of one ambiguous return, so together they count as one hit);
        None = every weight 1. `free` (a `FreeRays` in the world frame): rays that met nothing
        up to their ends, free samples only (an FLS beam without a return).
        """
        X, y, sw = self.weighted_dataset(origin_world, points_world, self.frames, weights, free)
        new = self._insert(X, y)
        self._learn(X, y, sw, self.frames)
        self.frames, nh = self.frames + 1, int(y.sum())
        return UpdateStats(hits=nh, free=len(y) - nh, new_anchors=new)

    def update_batch(self, frames: Iterable[tuple[Any, ...]]) -> UpdateStats:
        """Learn (origin, points[, weights]) frames as `update`, all their anchors made first."""
        data = []
        for i, frame in enumerate(frames):
            if len(frame) not in (2, 3):
                raise InputError("update_batch: expected (origin, points[, weights]) per frame")
            w = frame[2] if len(frame) == 3 else None
            data.append(self.weighted_dataset(frame[0], frame[1], self.frames + i, w))
        new = sum(self._insert(X, y) for X, y, _ in data)
        for i, (X, y, sw) in enumerate(data):
            self._learn(X, y, sw, self.frames + i)
        self.frames += len(data)
        nh = int(sum(y.sum() for _, y, _ in data))
        return UpdateStats(hits=nh, free=sum(len(y) for _, y, _ in data) - nh, new_anchors=new)

    def _insert(self, X: np.ndarray, y: np.ndarray) -> int:
        """Anchors: every hit's cell, free cells per `sparse_free_anchors`; at `anchor_prior`."""
        before = self._store.size
        if not self.params.sparse_free_anchors:
            new = self._store.insert(X)
        else:
            new = self._store.insert_labelled(X, y)  # X[y == 1]'s cells, then X[y != 1]'s sparse
        self._fit_arrays()
        self._prec[before : self._store.size] = self.params.bayes_prior  # _bayes.py
        if self.params.anchor_prior != 0.0:
            self._w[before : self._store.size] = self.params.anchor_prior
        return new

    def _learn(self, X: np.ndarray, y: np.ndarray, sw: np.ndarray | None, frame_index: int) -> None:
        p = self.params
        if len(X) == 0:
            return
        # each epoch's rng.permutation(len(X)), numpy's bits in a kernel (_perm.py, issue 18)
        orders = permutations(reseed(self._rng[1], [self.seed, frame_index, 1]), p.epochs, len(X))
        if p.optimiser != "sgd":  # diagonal-Laplace Newton steps instead of SGD: _bayes.py
            return B.learn(self, X, y, _NO_WEIGHTS if sw is None else sw, orders)
        rest = (y, _NO_WEIGHTS if sw is None else sw, orders, self._w, self._acc, self._grad,
                self._mark, p.learning_rate, p.preconditioner == "adagrad", p.reg_lambda,
                p.l1_ratio if p.regulariser == "elastic_net" else 0.0, p.minibatch)  # fmt: skip
        st = self._store
        if st.search == "hash" and p.neighbours >= 27 and p.epochs == 1:
            # each point's features computed as it is visited: the same weights (issue 18)
            X = np.ascontiguousarray(X, dtype=np.float64)
            L.sgd_hash(X, st.spacing, self._M, st.cutoff**2, self._norm, *st.lookup(), *rest)
        else:
            L.sgd(*st.features(X, self._M, p.neighbours, self._norm), *rest)

    # -- queries -------------------------------------------------------------------------
    def query(self, points: Any) -> np.ndarray:
        """P(occupied) (M,) float64 in [0,1] at points (M,3); exactly 0.5 far from all anchors."""
        X = as_points(points, "query points")
        self._fit_arrays()
        w, readout = self._read()
        if self.params.optimiser == "bayes_moderated":  # the predictive variance: _bayes.py
            return B.query_moderated(self, X, w, readout)
        out = np.empty(len(X))
        for a in range(0, len(X), _QUERY_CHUNK):
            b = a + _QUERY_CHUNK
            out[a:b] = self._store.query(
                X[a:b], self._M, self.params.neighbours, self._norm, w, readout
            )
        return out

    def untempered(self) -> HilbertMap:
        """This map read at T = 1 (a view sharing its state): what the fusion and mirror read."""
        view = copy.copy(self)
        view._scale = 1.0
        return view

    def _read(self) -> tuple[np.ndarray, tuple[float, float]]:
        """The weights and readout of the queries: at `temperature` T, w / T (and prior / T)."""
        if self._scale == 1.0:
            return self._w, self._readout
        return self._w * self._scale, (self._readout[0] * self._scale, self._readout[1])

    def query_grid(self, spec: GridSpec) -> np.ndarray:
        """P(occupied) at the cell centres of `spec` (float32): splatted anchors if k >= 27."""
        if self.params.neighbours < 27:
            return self.query(spec.centres()).astype(np.float32).reshape(spec.shape)
        st = self._store
        self._fit_arrays()
        w, readout = self._read()
        if self.params.optimiser == "bayes_moderated":
            return B.grid_moderated(self, w, readout, spec)
        origin, shape = np.asarray(spec.origin, np.float64), np.asarray(spec.shape, np.int64)
        # L.splat_grid's bits, summed again only where the anchors changed (issue 18)
        return S.grid(st, w, self._M, origin, float(spec.resolution), shape, self._norm, *readout)

    # -- persistence ---------------------------------------------------------------------
    def save(self, path: str | Path) -> Path:
        """Write the state to an .npz (no pickle), atomically (hfrecon.atomic)."""
        path = Path(path)
        n, extra = self.num_anchors, self._seabed.state() | self._gate.state() | self._ratio.state()
        extra |= self._support.state()
        extra |= (self.seabed_hits.state() if self.seabed_hits else {}) | B.state(self)
        state = {
            "format": np.array(FORMAT),
            "params": np.array(json.dumps(self.params.__dict__)),
            "seed": np.array(self.seed, dtype=np.int64),
            "frames": np.array(self.frames, dtype=np.int64),
            "anchor_cells": self._store.cells[:n].copy(),
            "weights": self._w[:n].copy(),
            "adagrad": self._acc[:n].copy(),
        } | extra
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
        hm._w[:n], hm._acc[:n] = w, acc
        B.restore(hm, s, n)
        hm._seabed.restore(s)
        hm.seabed_hits = SeabedHits.restored(s)
        hm._gate.restore(s)
        hm._ratio.restore(s)
        hm._support.restore(s)
        hm.frames = int(s["frames"])
        return hm
