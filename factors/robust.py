"""Robust weights for whitened residual components (IRLS).

Residual components are whitened (unit variance on clean data), so the tuning
constants are the textbook ones: Huber ``k = 1.345`` keeps 95 % efficiency on
Gaussian data, Tukey's biweight ``c = 4.685`` likewise, and rejects components
beyond ``c`` entirely (the paper's impulses are 30 sigma at mid noise).
"""

from __future__ import annotations

import numpy as np
from scipy.stats import chi2

HUBER_K = 1.345
TUKEY_C = 4.685
# 6-D Huber acts on the whitened norm, which is chi(6)-distributed on clean
# data (mean 2.35): a 1-D threshold would down-weight most clean samples.
HUBER_6D_K = float(np.sqrt(chi2.ppf(0.95, 6)))
# Samples whose whitened 6-D norm exceeds this are flagged as outliers.
OUTLIER_NORM_6D = float(np.sqrt(chi2.ppf(0.999, 6)))


def huber_weights(e: np.ndarray, k: float = HUBER_K) -> np.ndarray:
    """IRLS weights ``min(1, k / |e|)`` of whitened residuals ``e`` (any shape)."""
    a = np.abs(e)
    return np.where(a <= k, 1.0, k / np.maximum(a, 1e-300))


def tukey_weights(e: np.ndarray, c: float = TUKEY_C) -> np.ndarray:
    """IRLS weights ``(1 - (e/c)^2)^2`` inside ``|e| < c``, zero beyond."""
    t = np.clip(1.0 - (e / c) ** 2, 0.0, None)
    return t * t
