"""The fusion's own reading of the Hilbert map and its mirror image (issue 16, sixth pass).

The Hilbert-only grid the pipeline writes is the map as it is read (`hilbert.temperature`, its
length scale); the fusion may want another calibration of the same map. Before the rule, the
Hilbert and mirror experts' log-odds are optionally smoothed and scaled:

    logit P'_e = w_e * (G_sigma * logit P_e),    e in {hilbert, mirror}

with w_e = `fusion.hilbert_weight` / `fusion.mirror_weight` (the exponents of a tempered product
of experts: in the rules' sum of log-odds, logit P -> w logit P) and G_sigma a Gaussian of
`fusion.expert_blur_cells` cells (0: none). A cell the map knows nothing of (exactly 0.5: no
anchor in reach) stays exactly 0.5, so the rules' "unseen" tests read the same cells. With
`hilbert.temperature` T, no blur and both weights T, the experts are the untempered map's up to
float32 rounding (logit(sigmoid(x / T)) * T = x), so the fused map is today's while the
Hilbert-only grid is calibrated. With all weights 1 and no blur the rule is not wrapped at all
(the same objects, bit for bit).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from hfrecon.errors import ConfigError
from hfrecon.types import mask_box

Rule = Callable[[dict[str, np.ndarray]], np.ndarray]
EXPERTS = ("hilbert", "mirror")
_CLIP = 1e-7  # float32 P in (1e-7, 1 - 1e-7): logit within +-16.1
_PAD_SIGMAS = 4.0  # the blur's support around the target box


class Calibrated:
    """A fusion rule whose Hilbert and mirror experts are read through `calibrate` first (`fuse`
    unwraps it with `unwrap`; called directly it is the inner rule)."""

    def __init__(self, rule: Rule, *, hilbert_weight: float, mirror_weight: float, blur: float):
        for name, v in (("hilbert_weight", hilbert_weight), ("mirror_weight", mirror_weight)):
            if not np.isfinite(v) or v <= 0:
                raise ConfigError(f"fusion.{name} must be a finite number > 0, got {v}")
        if not np.isfinite(blur) or blur < 0:
            raise ConfigError(f"fusion.expert_blur_cells must be >= 0, got {blur}")
        self.rule = rule
        self.weights = {"hilbert": float(hilbert_weight), "mirror": float(mirror_weight)}
        self.blur = float(blur)

    def __call__(self, experts: dict[str, np.ndarray]) -> np.ndarray:
        return self.rule(experts)

    def __repr__(self) -> str:
        return f"Calibrated({self.rule!r}, weights={self.weights}, blur={self.blur})"


def wrap(rule: Rule, cfg) -> Rule:
    """`rule` read through the calibration of a FusionConfig (`hilbert_weight`, `mirror_weight`,
    `expert_blur_cells`); the rule itself when they are 1, 1 and 0."""
    hw = float(getattr(cfg, "hilbert_weight", 1.0))
    mw = float(getattr(cfg, "mirror_weight", 1.0))
    blur = float(getattr(cfg, "expert_blur_cells", 0.0))
    if hw == 1.0 and mw == 1.0 and blur == 0.0:
        return rule
    return Calibrated(rule, hilbert_weight=hw, mirror_weight=mw, blur=blur)


def inner(rule: Rule) -> Rule:
    """The rule a `Calibrated` wraps (any other rule: itself)."""
    return rule.rule if isinstance(rule, Calibrated) else rule


def calibrate(p: np.ndarray, weight: float, blur: float, mask: np.ndarray) -> np.ndarray:
    """sigmoid(weight * (G_blur * logit p)) as float32, cells at exactly 0.5 kept at 0.5. The
    blur runs over the target box `mask` and `4 blur` cells around it (outside: weight only)."""
    from scipy.ndimage import gaussian_filter

    p = np.asarray(p)
    if weight == 1.0 and blur == 0:
        return p
    if blur == 0:  # per cell: only the cells the map knows something of (often a quarter)
        out = np.full(p.shape, 0.5, np.float32)
        known = p != 0.5
        q = np.clip(p[known].astype(np.float64), _CLIP, 1.0 - _CLIP)
        out[known] = 1.0 / (1.0 + np.exp(-float(weight) * np.log(q / (1.0 - q))))
        return out
    q = np.clip(p.astype(np.float64), _CLIP, 1.0 - _CLIP)
    z = np.log(q / (1.0 - q))
    if blur > 0:
        box = mask_box(np.asarray(mask, bool), int(np.ceil(_PAD_SIGMAS * blur)))
        if box is not None:
            z[box] = gaussian_filter(z[box], blur, mode="nearest", truncate=_PAD_SIGMAS)
    out = (1.0 / (1.0 + np.exp(-float(weight) * z))).astype(np.float32)
    out[p == 0.5] = 0.5
    return out


def unwrap(
    grids: dict[str, np.ndarray], mask: np.ndarray, rule: Rule
) -> tuple[dict[str, np.ndarray], Rule]:
    """The grids the fusion reads and the rule to apply: for a `Calibrated` rule, a new dict
    with its Hilbert and mirror grids calibrated (the caller's dict and arrays untouched) and the
    inner rule; otherwise the arguments themselves."""
    if not isinstance(rule, Calibrated):
        return grids, rule
    out = dict(grids)
    for name in EXPERTS:
        if name in out:
            out[name] = calibrate(out[name], rule.weights[name], rule.blur, mask)
    return out, rule.rule
