"""The Hilbert map's hyper-parameters and the checks of its inputs (at the library boundary)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from hfrecon.errors import ConfigError, InputError

if TYPE_CHECKING:
    from hfrecon.config import HilbertConfig

NORMS = {"none": 0, "sum": 1}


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
    anchor_prior: float
    readout: str
    weak_band: float
    temperature: float = 1.0
    seabed_free_per_hit: float = 0.0  # seabed_free.py; 0 = off (maps saved before: off)
    seabed_free_cut: float = 0.15
    seabed_free_depth: float = 0.6
    seabed_free_band: float = 0.5
    seabed_free_above: float = 0.0
    seabed_free_tile: float = 0.0
    seabed_free_clear: float = 0.0
    hit_gate: float = 0.0  # hit_gate.py; 0 = off (maps saved before: off)
    optimiser: str = "sgd"  # "bayes", "bayes_moderated": _bayes.py (maps saved before: sgd)
    bayes_prior: float = 1.0
    hit_ratio: float = 0.0  # hit_ratio.py; 0 = off (maps saved before: off)
    hit_ratio_floor: float = 0.1
    hit_ratio_stop: float = 0.3
    hit_ratio_window: float = 1.0
    hit_ratio_free: str = "off"
    hit_ratio_count: float = 0.0
    hit_ratio_power: float = 1.0
    hit_ratio_seen: float = 0.0
    hit_support: float = 0.0  # hit_support.py; 0 = off (maps saved before: off)
    hit_support_floor: float = 0.0
    hit_support_cell: float = 0.0
    hit_support_peak: int = 0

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
        for name in ("free_margin_range", "free_cone_deg", "anchor_prior"):
            v.setdefault(name, 0.0)  # maps saved before issue 16 had none of these
        v.setdefault("readout", "logit")
        v.setdefault("weak_band", 0.02)
        v.setdefault("temperature", 1.0)  # maps saved before the readout temperature
        return cls(**v)


def length_scale_inverse(p: Params) -> np.ndarray:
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


def check_params(p: Params) -> None:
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
        (p.feature_norm in NORMS, f"feature_norm must be one of {sorted(NORMS)}"),
        (p.anchor_prior <= 0 and np.isfinite(p.anchor_prior), "anchor_prior must be <= 0"),
        (p.readout in ("logit", "evidence"), "readout must be logit or evidence"),
        (0 < p.weak_band < 0.5, "weak_band must be in (0, 0.5)"),
        (p.temperature > 0 and np.isfinite(p.temperature), "temperature must be > 0"),
        (0 <= p.seabed_free_per_hit <= 16, "seabed_free_per_hit must be in [0, 16]"),
        (p.seabed_free_cut >= 0 and p.seabed_free_depth > 0, "seabed_free cut >= 0, depth > 0"),
        (p.seabed_free_band > 0, "seabed_free_band must be > 0"),
        (p.seabed_free_above >= 0, "seabed_free_above must be >= 0"),
        (p.seabed_free_tile >= 0, "seabed_free_tile must be >= 0"),
        (0 <= p.seabed_free_clear <= 1, "seabed_free_clear must be in [0, 1]"),
        (0 <= p.hit_gate <= 100 and np.isfinite(p.hit_gate), "hit_gate must be in [0, 100]"),
        (p.optimiser in ("sgd", "bayes", "bayes_moderated"), "optimiser: sgd or bayes[_moderated]"),
        (p.bayes_prior > 0 and np.isfinite(p.bayes_prior), "bayes_prior must be > 0"),
        (0 <= p.hit_ratio <= 1 and 0 <= p.hit_ratio_floor <= 1, "hit_ratio(_floor) in [0, 1]"),
        (0 <= p.hit_ratio_stop < p.hit_ratio_window <= 10, "0 <= hit_ratio_stop < window <= 10"),
        (0 <= p.hit_ratio_count <= 100, "hit_ratio_count must be in [0, 100]"),
        (0 < p.hit_ratio_power <= 16, "hit_ratio_power must be in (0, 16]"),
        (0 <= p.hit_ratio_seen <= 1e4, "hit_ratio_seen must be in [0, 1e4]"),
        (p.hit_ratio_free in ("off", "pass", "cell"), "hit_ratio_free: off, pass or cell"),
        (p.hit_ratio_count == 0 or p.hit_ratio_count >= 1, "hit_ratio_count: 0 or >= 1"),
        (0 <= p.hit_support <= 1000 and 0 <= p.hit_support_floor <= 1, "hit_support(_floor)"),
        (0 <= p.hit_support_cell <= 10, "hit_support_cell must be in [0, 10] m"),
        (0 <= p.hit_support_peak <= 5, "hit_support_peak must be in [0, 5]"),
    ]
    for ok, msg in checks:
        if not ok:
            raise ConfigError(f"hilbert: {msg}")


def as_points(points: Any, what: str) -> np.ndarray:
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


def as_weights(weights: Any, n: int) -> np.ndarray:
    """Validate per-point weights (n,) in (0, 1] at the boundary."""
    try:
        w = np.asarray(weights, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError("weights: expected an (N,) array of numbers in (0, 1]") from None
    if w.shape != (n,):
        raise InputError(f"weights: expected shape ({n},) (one per point), got {w.shape}")
    if not np.all((w > 0) & (w <= 1)):
        raise InputError("weights: every weight must be in (0, 1] (drop zero-weight points)")
    return np.ascontiguousarray(w)
