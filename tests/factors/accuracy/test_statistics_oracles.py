"""The accuracy block's hand-written statistics against independent references: Koenker's Breusch-Pagan and the
lag-1 portmanteau against statsmodels (a test dependency only), the MAD start against scipy's
``median_abs_deviation``, the p-values against ``scipy.stats.chi2``. They stay hand-written because the
calibration path must not import ``scipy.stats`` (~1.5 s; tests/app/cli/test_start_up.py) and because the
portmanteau runs over kept pairs of several sessions, which the libraries do not do."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats
from scipy.special import chdtrc
from statsmodels.stats.diagnostic import acorr_ljungbox, het_breuschpagan

from factors.accuracy.structure_tests import koenker_lm, lag1_portmanteau
from factors.thresholds import MAD_TO_SIGMA


@pytest.mark.parametrize("seed", range(5))
def test_koenker_breusch_pagan_is_statsmodels(seed):
    rng = np.random.default_rng(seed)
    n = 60 + 20 * seed
    Z = np.column_stack([np.ones(n), rng.uniform(15, 90, n), rng.uniform(-10, 30, n)])
    resid = rng.standard_normal(n) * (1 + 0.01 * seed * Z[:, 1])  # heteroscedastic from seed 1 on
    ours = koenker_lm(resid**2, Z)
    lm, lm_p, _f, _f_p = het_breuschpagan(resid, Z, robust=True)
    assert ours == pytest.approx(lm, rel=1e-10)
    assert chdtrc(2, ours) == pytest.approx(lm_p, rel=1e-8)
    assert koenker_lm(np.full(n, 2.0), Z) is None  # a constant y carries no trend


@pytest.mark.parametrize("seed", range(5))
def test_the_lag1_portmanteau_is_statsmodels_box_pierce_over_pairs(seed):
    rng = np.random.default_rng(seed)
    n = 40 + 15 * seed
    x = np.empty(n)
    x[0] = rng.standard_normal()
    for t in range(1, n):  # AR(1) with coefficient 0.1 * seed
        x[t] = 0.1 * seed * x[t - 1] + rng.standard_normal()
    ours, dof = lag1_portmanteau([(x, np.ones(n, bool))])
    bp = float(acorr_ljungbox(x, lags=[1], boxpierce=True)["bp_stat"].iloc[0])
    assert dof == 1 and ours == pytest.approx(bp * (n - 1) / n, rel=1e-10)  # n - 1 pairs weigh r1, not n
    # two series: the statistics and the dof add up
    y = rng.standard_normal(n)
    both, dof2 = lag1_portmanteau([(x, np.ones(n, bool)), (y, np.ones(n, bool))])
    alone, _ = lag1_portmanteau([(y, np.ones(n, bool))])
    assert dof2 == 2 and both == pytest.approx(ours + alone, rel=1e-12)


def test_the_portmanteau_skips_rejected_samples_and_short_series():
    rng = np.random.default_rng(3)
    x = rng.standard_normal(50)
    kept = np.ones(50, bool)
    kept[[10, 11, 30]] = False
    spoiled = x.copy()
    spoiled[[10, 11, 30]] = 1e6  # a rejected sample's value never enters
    assert lag1_portmanteau([(spoiled, kept)]) == pytest.approx(lag1_portmanteau([(x, kept)]), rel=1e-12)
    assert lag1_portmanteau([(x[:10], np.ones(10, bool))]) == (0.0, 0)  # 9 pairs: too few


def test_the_mad_start_is_scipys_median_abs_deviation_about_zero():
    rng = np.random.default_rng(7)
    e = rng.standard_normal((300, 6)) * 0.7
    e[::17] += 25.0  # impulses barely move a median
    ours = MAD_TO_SIGMA * np.median(np.abs(e))
    theirs = stats.median_abs_deviation(e, axis=None, center=lambda x, axis: 0.0, scale=1 / MAD_TO_SIGMA)
    assert ours == pytest.approx(theirs, rel=1e-12)
    normal = stats.median_abs_deviation(e, axis=None, center=lambda x, axis: 0.0, scale="normal")
    assert ours == pytest.approx(normal, rel=2e-6)  # 1.4826 is 1 / Phi^-1(3/4) = 1.482602... rounded


def test_the_p_values_are_the_chi_square_tail():
    for dof in (1, 2, 6, 40):
        for statistic in (0.5, 3.0, 12.0, 80.0):
            assert chdtrc(dof, statistic) == pytest.approx(stats.chi2.sf(statistic, dof), rel=1e-12)
