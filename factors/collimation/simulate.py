"""Collimation data with a known truth: gravity flexure in sin/cos of elevation, a thermal term, optionally a drift
in time that follows the temperature, and a share of bad wavefront solutions that spoil every axis at once.

The truth is a :class:`factors.collimation.model.CollimationModel`-like table of coefficients per axis (mm or deg
per term unit); rows are nights of observing over ``days`` days, elevations uniform in 15-88 deg.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from factors.collimation.data import CollimationData
from factors.collimation.model import DAY_S, basis

START_S = 1_790_000_000.0  # 2026-09-20, the first night's seconds since the epoch
# Flexure of a 12 m class subreflector mount (mm and deg per unit term), thermal 0.01-0.03 mm/C
TRUTH = {
    "x_mm": {"1": 0.10, "sin_el": 0.05, "cos_el": -0.08, "T": 0.004},
    "y_mm": {"1": -0.20, "sin_el": 0.30, "cos_el": 0.80, "T": -0.010},
    "z_mm": {"1": 1.50, "sin_el": -0.60, "cos_el": 1.20, "T": 0.025},
    "rx_deg": {"1": 0.005, "sin_el": -0.002, "cos_el": 0.010, "T": 0.0002},
    "ry_deg": {"1": -0.003, "sin_el": 0.001, "cos_el": -0.004, "T": -0.0001},
}
NOISE = {"x_mm": 0.02, "y_mm": 0.02, "z_mm": 0.01, "rx_deg": 0.001, "ry_deg": 0.001}
DRIFT_PER_DAY = {"x_mm": 0.002, "y_mm": -0.003, "z_mm": 0.006, "rx_deg": 0.0001, "ry_deg": 0.0}


@dataclass(frozen=True, kw_only=True)
class SimulatedCollimation:
    """Data, the truth behind it and which rows were spoiled.

    Attributes:
        data: the rows (file order = time order).
        truth: axis -> term -> coefficient (``time`` per day since the first row).
        noise: axis -> 1-sigma of a good solution.
        bad: (N,) rows spoiled on every axis.
    """

    data: CollimationData
    truth: dict[str, dict[str, float]]
    noise: dict[str, float]
    bad: np.ndarray

    def true_values(self, elevation_deg, temperature_c, time_s) -> dict[str, np.ndarray]:
        """Noise-free pose components at points (deg, C, seconds since the epoch)."""
        days = (np.asarray(time_s, dtype=float) - self.data.time_s.min()) / DAY_S
        out = {}
        for axis, terms in self.truth.items():
            names = tuple(terms)
            out[axis] = basis(names, elevation_deg, temperature_c, days) @ np.array([terms[t] for t in names])
        return out


def conditions(n: int, rng: np.random.Generator, days: float, confounded: bool) -> tuple[np.ndarray, ...]:
    """(elevation deg, temperature C, time s) of n rows in time order: nights over ``days`` days; the temperature
    follows the season (with ``confounded``: steadily, so that it tracks time) or changes night to night."""
    night = np.sort(rng.uniform(0, days, n).round(0))
    time_s = START_S + (night + np.sort(rng.uniform(0.1, 0.4, n))) * DAY_S
    elevation = rng.uniform(15.0, 88.0, n)
    day = (time_s - START_S) / DAY_S
    if confounded:
        temperature = 2.0 + 0.6 * day + rng.normal(0, 1.5, n)
    else:
        temperature = 8.0 + rng.uniform(-6, 6, int(days) + 1)[night.astype(int)] + rng.normal(0, 0.5, n)
    return elevation, temperature, time_s


def simulate_collimation(
    n_rows: int = 120,
    seed: int = 0,
    bad_share: float = 0.02,
    confounded: bool = False,
    drift: bool | None = None,
    days: float = 30.0,
    axes: tuple[str, ...] = tuple(TRUTH),
    double_angle_mm: float = 0.0,
) -> SimulatedCollimation:
    """Seeded collimation rows with a known truth (module docstring).

    Args:
        n_rows: rows N.
        seed: of the generator.
        bad_share: share of rows spoiled on every axis by 8-20 sigma (bad wavefront solutions).
        confounded: the temperature tracks time (a season), and a drift in time is in the truth.
        drift: a drift in time in the truth (default: ``confounded``).
        days: the span of the nights.
        axes: the axes logged.
        double_angle_mm: a flexure in sin(2 el) and cos(2 el) of this amplitude on z (mm), beyond the default terms.
    """
    rng = np.random.default_rng(seed)
    elevation, temperature, time_s = conditions(n_rows, rng, days, confounded)
    with_drift = confounded if drift is None else drift
    truth = {a: {**TRUTH[a], **({"time": DRIFT_PER_DAY[a]} if with_drift else {})} for a in axes}
    if double_angle_mm and "z_mm" in truth:
        truth["z_mm"] |= {"sin_2el": 0.6 * double_angle_mm, "cos_2el": -0.8 * double_angle_mm}
    bad = np.zeros(n_rows, dtype=bool)
    bad[rng.choice(n_rows, round(bad_share * n_rows), replace=False)] = True
    days_of = (time_s - time_s.min()) / DAY_S
    values = {}
    for axis, terms in truth.items():
        names = tuple(terms)
        clean = basis(names, elevation, temperature, days_of) @ np.array([terms[t] for t in names])
        spoil = rng.uniform(8, 20, n_rows) * rng.choice([-1.0, 1.0], n_rows) * NOISE[axis]
        values[axis] = clean + rng.normal(0, NOISE[axis], n_rows) + np.where(bad, spoil, 0.0)
    data = CollimationData(
        elevation_deg=elevation,
        temperature_c=temperature,
        time_s=time_s,
        values=values,
        metadata={"simulated": True, "seed": seed},
    )
    return SimulatedCollimation(data=data, truth=truth, noise={a: NOISE[a] for a in axes}, bad=bad)
