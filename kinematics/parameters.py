"""The layout of the calibrated parameters: which unknowns each leg carries, their names and units.

Every unknown belongs to one leg, so the parameter vector is leg-major: leg 1's
block, then leg 2's, ... (docs/formats.md). A leg's block always starts with the
seven kinematic parameters ``dp{i}x, dp{i}y, dp{i}z, dl{i}, db{i}x, db{i}y,
db{i}z`` (mm); optional columns follow:

* ``ds{i}``: length-scale error (dimensionless), the 48-parameter model;
* ``ga{i}``, ``gb{i}``: gravity term coefficients ``a_i``, ``b_i`` (mm), see :mod:`kinematics.conditions`;
* ``ta{i}``: thermal expansion coefficient ``alpha_i`` (1/K).

The kinematic columns and ``ds`` are the *static* part (what a Geometry holds);
the condition columns follow them.

Sizes are derived from the layout (``per_leg``, ``n_params``); nothing else
should spell 42 or 48.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from kinematics.errors import InputError

N_LEGS = 6
KINEMATIC_COLUMNS: tuple[tuple[str, str], ...] = (
    ("dp{}x", "mm"),
    ("dp{}y", "mm"),
    ("dp{}z", "mm"),
    ("dl{}", "mm"),
    ("db{}x", "mm"),
    ("db{}y", "mm"),
    ("db{}z", "mm"),
)
SCALE_COLUMNS: tuple[tuple[str, str], ...] = (("ds{}", "1"),)
GRAVITY_COLUMNS: tuple[tuple[str, str], ...] = (("ga{}", "mm"), ("gb{}", "mm"))
THERMAL_COLUMNS: tuple[tuple[str, str], ...] = (("ta{}", "1/K"),)
# Parameter groups, for priors and reports: column index within a leg block -> group name.
GROUP_OF_COLUMN = {
    "dp": "platform_joints_mm",
    "db": "base_joints_mm",
    "dl": "length_offsets_mm",
    "ds": "length_scales",
    "ga": "gravity_mm",
    "gb": "gravity_mm",
    "ta": "thermal_per_k",
}


@dataclass(frozen=True)
class ParameterLayout:
    """Which unknowns each leg carries.

    Attributes:
        scale_factors: the leg carries a length-scale error ``ds{i}`` (48-parameter model).
        gravity: the leg carries the gravity term's ``ga{i}``, ``gb{i}`` (mm).
        thermal: the leg carries the thermal term's ``ta{i}`` (1/K).
    """

    scale_factors: bool = False
    gravity: bool = False
    thermal: bool = False

    @classmethod
    def for_terms(cls, scale_factors: bool, terms: tuple[str, ...] | list[str]) -> ParameterLayout:
        """The layout of a model with ``terms`` (a subset of ``("gravity", "thermal")``)."""
        return cls(scale_factors, "gravity" in terms, "thermal" in terms)

    @property
    def terms(self) -> tuple[str, ...]:
        """The condition terms this layout carries."""
        return tuple(t for t, on in (("gravity", self.gravity), ("thermal", self.thermal)) if on)

    @property
    def static(self) -> ParameterLayout:
        """The layout without condition terms (42 or 48 parameters: what a Geometry holds)."""
        return ParameterLayout(self.scale_factors)

    @property
    def columns(self) -> tuple[tuple[str, str], ...]:
        """(name pattern, unit) of each column of a leg block, in order."""
        return (
            KINEMATIC_COLUMNS
            + (SCALE_COLUMNS if self.scale_factors else ())
            + (GRAVITY_COLUMNS if self.gravity else ())
            + (THERMAL_COLUMNS if self.thermal else ())
        )

    @property
    def per_leg(self) -> int:
        """Parameters per leg (7, or 8 with the scale error)."""
        return len(self.columns)

    @property
    def n_params(self) -> int:
        """Total number of parameters (6 legs times ``per_leg``)."""
        return N_LEGS * self.per_leg

    @property
    def n_kinematic(self) -> int:
        """Number of kinematic parameters (joints and offsets), 42."""
        return N_LEGS * len(KINEMATIC_COLUMNS)

    @property
    def names(self) -> tuple[str, ...]:
        """Parameter names in order, e.g. ``dp1x ... db6z`` (and ``ds{i}`` inside each leg's block)."""
        return tuple(pattern.format(i) for i in range(1, N_LEGS + 1) for pattern, _ in self.columns)

    @property
    def units(self) -> tuple[str, ...]:
        """Unit of each parameter ("mm" or "1")."""
        return tuple(unit for _ in range(N_LEGS) for _, unit in self.columns)

    @property
    def groups(self) -> tuple[str, ...]:
        """Prior group of each parameter (``platform_joints_mm``, ``base_joints_mm``, ...)."""
        return tuple(GROUP_OF_COLUMN[pattern[:2]] for _ in range(N_LEGS) for pattern, _ in self.columns)

    def column(self, prefix: str) -> int:
        """Index within a leg block of the column whose name starts with ``prefix`` (e.g. ``"ds"``)."""
        for k, (pattern, _) in enumerate(self.columns):
            if pattern.startswith(prefix):
                return k
        raise KeyError(prefix)

    def blocks(self, theta: np.ndarray) -> np.ndarray:
        """(6, per_leg) per-leg blocks of a (n_params,) vector."""
        theta = np.asarray(theta, dtype=float)
        if theta.shape != (self.n_params,):
            raise InputError("parameters", f"expected shape [{self.n_params}], got {list(theta.shape)}")
        return theta.reshape(N_LEGS, self.per_leg)

    def kinematic_part(self, theta: np.ndarray) -> np.ndarray:
        """(42,) kinematic parameters of a full (n_params,) vector."""
        return self.blocks(theta)[:, : len(KINEMATIC_COLUMNS)].reshape(-1)

    def static_indices(self) -> np.ndarray:
        """(n_static,) indices of the static parameters (kinematic and ``ds``) in a full vector."""
        k = self.static.per_leg
        return np.array([self.per_leg * i + j for i in range(N_LEGS) for j in range(k)])

    def static_part(self, theta: np.ndarray) -> np.ndarray:
        """(42 or 48,) the static parameters of a full (n_params,) vector (what ``Geometry.with_parameters`` takes)."""
        return np.asarray(theta, dtype=float)[self.static_indices()]

    def term_indices(self, term: str) -> np.ndarray:
        """Indices in a full vector of one condition term's parameters (``"gravity"``: 12, ``"thermal"``: 6)."""
        prefixes = ("ga", "gb") if term == "gravity" else ("ta",)
        cols = [self.column(p) for p in prefixes]
        return np.array([self.per_leg * i + c for i in range(N_LEGS) for c in cols])

    @classmethod
    def from_names(cls, names: list[str] | tuple[str, ...], field_name: str = "parameters") -> ParameterLayout:
        """The layout whose names are ``names`` (as listed in a Result document).

        Raises:
            InputError: when no known layout has these names.
        """
        for layout in _all_layouts():
            if tuple(names) == layout.names:
                return layout
        raise InputError(field_name, f"unknown parameter layout ({len(names)} names, starting {list(names[:3])})")

    @classmethod
    def of_size(cls, n_params: int, field_name: str = "parameters") -> ParameterLayout:
        """The layout with ``n_params`` parameters (42 or 48)."""
        for layout in (cls(), cls(scale_factors=True)):
            if layout.n_params == n_params:
                return layout
        raise InputError(field_name, f"no parameter layout has {n_params} parameters")


def _all_layouts() -> tuple[ParameterLayout, ...]:
    return tuple(ParameterLayout(s, g, t) for g in (False, True) for t in (False, True) for s in (False, True))
