"""Linear expansion coefficients of the materials legs and plates are made of (1/K), for priors and plausibility.

Each entry is ``(nominal, low, high)``: the handbook value of the common grades and the range that covers
them (e.g. steel: carbon steels ~11-13 ppm/K, austenitic stainless ~16-17.3 ppm/K). A declared material sets
the prior of its coefficient (mean the nominal, 1-sigma a quarter of the range: the range is +-2 sigma) and
the range the report checks the estimate against (docs/conditions.md, "Materials").
"""

from __future__ import annotations

MATERIALS: dict[str, tuple[float, float, float]] = {
    "steel": (1.2e-5, 1.0e-5, 1.75e-5),
    "aluminium": (2.3e-5, 2.1e-5, 2.45e-5),
    "titanium": (8.6e-6, 8.0e-6, 9.8e-6),
    "invar": (1.2e-6, 0.5e-6, 2.0e-6),
    "cfrp": (0.5e-6, -1.0e-6, 3.0e-6),
}
MATERIAL_NAMES = tuple(MATERIALS)


def material_prior(material: str) -> tuple[float, float]:
    """(mean, 1-sigma) 1/K of the prior a declared ``material`` sets (module docstring)."""
    nominal, low, high = MATERIALS[material]
    return nominal, (high - low) / 4.0


def plausible_range(material: str) -> tuple[float, float]:
    """(low, high) 1/K: the expansion coefficients ``material`` comes in."""
    _, low, high = MATERIALS[material]
    return low, high
