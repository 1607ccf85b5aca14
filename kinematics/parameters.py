"""The layout of the calibrated parameters: which unknowns each leg carries, their names and units.

Every unknown belongs to one leg, so the parameter vector is leg-major: leg 1's
block, then leg 2's, ... (docs/formats.md). A leg's block always starts with the
seven kinematic parameters ``dp{i}x, dp{i}y, dp{i}z, dl{i}, db{i}x, db{i}y,
db{i}z`` (mm); optional columns follow:

* ``ds{i}``: length-scale error (dimensionless), the 48-parameter model;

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
# Parameter groups, for priors and reports: column index within a leg block -> group name.
GROUP_OF_COLUMN = {
    "dp": "platform_joints_mm",
    "db": "base_joints_mm",
    "dl": "length_offsets_mm",
    "ds": "length_scales",
}


@dataclass(frozen=True)
class ParameterLayout:
    """Which unknowns each leg carries.

    Attributes:
        scale_factors: the leg carries a length-scale error ``ds{i}`` (48-parameter model).
    """

    scale_factors: bool = False

    @property
    def columns(self) -> tuple[tuple[str, str], ...]:
        """(name pattern, unit) of each column of a leg block, in order."""
        return KINEMATIC_COLUMNS + (SCALE_COLUMNS if self.scale_factors else ())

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

    @classmethod
    def from_names(cls, names: list[str] | tuple[str, ...], field_name: str = "parameters") -> ParameterLayout:
        """The layout whose names are ``names`` (as listed in a Result document).

        Raises:
            InputError: when no known layout has these names.
        """
        for layout in (cls(), cls(scale_factors=True)):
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
