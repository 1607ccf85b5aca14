"""How many (elevation, temperature) conditions to measure at, and where (docs/conditions.md, "Designing").

With condition terms, each leg carries ``F`` per-session functions the model fits
across sessions: its length offset, ``cos el`` and ``sin el`` (gravity) and the
temperature (thermal). ``F`` sessions are absorbed exactly, whatever happened in
them: nothing is left to see an effect the terms lack. The plan therefore asks
for ``F + 2`` calibration conditions (so that leaving one out for
cross-validation still leaves a redundant one) and one more, held out, for
validation. Elevations are spread evenly over the range; temperatures evenly
too, in the order that makes them least explained by elevation (so that the two
terms are not confounded).
"""

from __future__ import annotations

from collections.abc import Sequence
from itertools import permutations

import numpy as np

from kinematics.conditions import (
    ELEVATION_RANGE_DEG,
    TEMPERATURE_RANGE_C,
    TERMS,
    conditions_to_dict,
    with_base_terms,
)
from kinematics.errors import InputError

DEFAULT_ELEVATION_RANGE_DEG = (20.0, 88.0)
DEFAULT_TEMPERATURE_RANGE_C = (5.0, 20.0)
EXTRA_CONDITIONS = 2  # beyond the per-leg functions: one for cross-validation, one redundant
MAX_PERMUTATIONS = 5040  # 7!: beyond it a seeded sample of orders


def per_leg_functions(terms: Sequence[str]) -> int:
    """Functions per leg the model fits across sessions: the offset, cos and sin el (gravity), T (thermal)."""
    return 1 + 2 * ("gravity" in terms) + ("thermal" in terms)


def temperature_explained_by_elevation(el_deg: np.ndarray, T: np.ndarray) -> float:
    """R^2 of temperatures (N,) C regressed on [1, cos el, sin el] of elevations (N,) deg (1: fully confounded)."""
    el = np.deg2rad(el_deg)
    A = np.stack([np.ones_like(el), np.cos(el), np.sin(el)], axis=1)
    centred = T - T.mean()
    total = float(centred @ centred)
    if total == 0:
        return 0.0
    fit, *_ = np.linalg.lstsq(A, T, rcond=None)
    rest = T - A @ fit
    return float(1.0 - rest @ rest / total)


def _range(value: Sequence[float], name: str, limits: tuple[float, float], unit: str) -> tuple[float, float]:
    low, high = (float(v) for v in value)
    if not (limits[0] <= low < high <= limits[1]):
        raise InputError(name, f"expected [min, max] with min < max inside [{limits[0]:g}, {limits[1]:g}] {unit}")
    return low, high


def _temperatures(terms: Sequence[str], el: np.ndarray, t_low: float, t_high: float, seed: int) -> np.ndarray:
    """(n,) the temperatures to pair with elevations (n,): in the order least explained by elevation."""
    n = el.size
    levels = np.linspace(t_low, t_high, n)
    if "thermal" in terms and "gravity" in terms:
        rng = np.random.default_rng(seed)
        orders = permutations(range(n)) if n <= 7 else (rng.permutation(n) for _ in range(MAX_PERMUTATIONS))
        best = min(orders, key=lambda order: temperature_explained_by_elevation(el, levels[list(order)]))
        return levels[list(best)]
    if "thermal" in terms:
        return levels[np.argsort(np.arange(n) % 2, kind="stable")]  # alternate: the temperature varies by itself
    return np.full(n, 0.5 * (t_low + t_high))


def condition_plan(
    terms: Sequence[str],
    elevation_range_deg: Sequence[float] = DEFAULT_ELEVATION_RANGE_DEG,
    temperature_range_c: Sequence[float] = DEFAULT_TEMPERATURE_RANGE_C,
    samples_per_condition: int = 30,
    seed: int = 0,
) -> dict:
    """The recommended conditions for ``terms`` (module docstring).

    Args:
        terms: condition terms to estimate (``gravity``, ``thermal``).
        elevation_range_deg: [min, max] the telescope can be measured at, deg.
        temperature_range_c: [min, max] expected over the campaign, degrees Celsius.
        samples_per_condition: poses per session (e.g. from ``subcal design``).
        seed: orders of the temperatures sampled beyond 7 conditions.

    Returns:
        ``{terms, per_leg_functions, calibration: [{elevation_deg, temperature_c}], held_out: {...},
        temperature_explained_by_elevation, samples_per_condition, why}``.

    Raises:
        InputError: naming the argument (unknown term, empty or inverted range).
    """
    unknown = [t for t in terms if t not in TERMS]
    if unknown or not terms:
        raise InputError("terms", f"expected one or more of {', '.join(TERMS)}, got {list(terms)}")
    terms = with_base_terms(terms)
    el_low, el_high = _range(elevation_range_deg, "elevation_range_deg", ELEVATION_RANGE_DEG, "deg")
    t_low, t_high = _range(temperature_range_c, "temperature_range_c", TEMPERATURE_RANGE_C, "C")
    f = per_leg_functions(terms)
    n = f + EXTRA_CONDITIONS
    el = np.linspace(el_low, el_high, n)
    T = _temperatures(terms, el, t_low, t_high, seed)
    held = np.array([0.5 * (el[n // 2 - 1] + el[n // 2]), 0.5 * (t_low + t_high)])
    return {
        "terms": list(terms),
        "per_leg_functions": f,
        "calibration": [conditions_to_dict(np.array(c)) for c in zip(el, T, strict=True)],
        "held_out": conditions_to_dict(held),
        "temperature_explained_by_elevation": temperature_explained_by_elevation(el, T) if "gravity" in terms else None,
        "samples_per_condition": int(samples_per_condition),
        "why": (
            f"each leg has {f} per-session constants the model fits (offset"
            + (", cos el, sin el" if "gravity" in terms else "")
            + (", temperature" if "thermal" in terms else "")
            + f"): {f} conditions would absorb any session effect; {n} leave one out for cross-validation with one "
            "to spare, and the held-out condition, inside the range, validates the terms"
            + (
                "; the pose-dependent terms are identified by the poses, not by more conditions: measure the "
                "designed poses at every condition"
                if "gravity-statics" in terms or "thermal-plates" in terms
                else ""
            )
        ),
    }
