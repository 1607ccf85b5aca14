"""Robust weights for whitened residual components (IRLS).

Residual components are whitened (unit variance on clean data). Huber
``k = 1.345`` is the textbook 95 %-efficiency constant. Tukey's biweight is used
with ``c = 3.5`` rather than the textbook 4.685: its solution only decides
which components to reject (those beyond ``c``; the final estimate is least
squares on the rest), and 3.5 costs a clean component a rejection probability
of only 4.7e-4 while catching impulses of 5 sigma, the paper's 0.5 mm impulse
at its high noise read as 1 sigma. Measured (``BENCHMARKS.md``, 20 paired
trials, high noise, +- = 1 sigma): c = 4.685 gave 1.20x the Cramer-Rao bound,
c = 4.0 1.02x, c = 3.5 0.97x; at mid noise all three are within 1 %.
"""

from __future__ import annotations

import numpy as np
from scipy.stats import chi2

HUBER_K = 1.345
TUKEY_C = 3.5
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
    """IRLS weights ``(1 - (e/c)^2)^2`` inside ``|e| < c``, zero beyond (any shape)."""
    t = np.clip(1.0 - (e / c) ** 2, 0.0, None)
    return t * t
