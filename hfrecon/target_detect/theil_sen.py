"""The detector's robust lines: scipy's Theil-Sen fit (the median of the pairwise slopes) of the
strips' and bins' points (the ridge, the flank, the near wing, the fin)."""

from __future__ import annotations

import numpy as np


def theil_sen(x, y) -> tuple[float, float]:
    """(slope, intercept) of y against x: `scipy.stats.theilslopes`, the intercept the median of
    y - slope x ("joint"). The x are strip or bin centres, distinct."""
    from scipy.stats import theilslopes

    slope, intercept = np.asarray(theilslopes(y, x, method="joint"), float)[:2]
    return float(slope), float(intercept)
