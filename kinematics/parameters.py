"""The layout of the calibrated parameters: which unknowns each leg carries, their names and units.

Every unknown belongs to one leg, so the parameter vector is leg-major: leg 1's
block, then leg 2's, ... (docs/formats.md). A leg's block always starts with the
seven kinematic parameters ``dp{i}x, dp{i}y, dp{i}z, dl{i}, db{i}x, db{i}y,
db{i}z`` (mm); optional columns follow:

* ``ds{i}``: length-scale error (dimensionless), the 48-parameter model;
* ``ga{i}``, ``gb{i}``: gravity term coefficients ``a_i``, ``b_i`` (mm), see :mod:`kinematics.conditions`;
* ``sw{i}``, ``sx{i}``, ``sy{i}``, ``sz{i}``: the ``gravity-statics`` term's coefficients (mm), leg i's
  compliance times the payload's weight and its first moment (:func:`kinematics.statics.statics_features`);
  they come with the gravity columns;
* ``ta{i}``: thermal expansion coefficient ``alpha_i`` (1/K);
* ``tb{i}``, ``tp{i}``: the ``thermal-plates`` term's expansion coefficients of the base and platform rings
  (1/K); one value shared by the legs, carried in every leg's block and held equal across the legs by
  constraint rows (:meth:`ParameterLayout.shared_constraints`), so that each leg's block stays whole;
  they come with the thermal column;
* ``bk{i}``: the ``backlash`` leg term's coefficient ``k_i`` (mm), leg i's length change per unit approach
  direction (:mod:`kinematics.backlash`); a leg term, not a condition term: it needs no conditions;
* ``pa{i}``, ``pb{i}``: the ``pitch`` leg term's sine and cosine amplitudes (mm) at the screws' lead
  (:attr:`ParameterLayout.pitch_lead_mm`);
* ``sl{i}``, ``sq{i}``: the ``stroke`` leg term's coefficients (mm) of ``u`` and ``u^2``, ``u`` the command
  over the stroke (:attr:`ParameterLayout.stroke_mm`) mapped to -1..1 (:mod:`kinematics.leg_terms`); without
  ``sl{i}`` in the 48-parameter model, whose ``ds{i}`` is the linear part;
* ``sa{i}``, ``sb{i}``, ``sc{i}``: the stroke term's spline part (mm), the changes of the curve's ``u^2``
  coefficient at the knots ``u`` = -0.5, 0, 0.5 (:func:`kinematics.leg_terms.stroke_knot_basis`) in orthonormal
  coordinates: ``sa`` their common part (equal changes: an S-curve like ``u^3``), ``sb``, ``sc`` their
  differences; their priors (``stroke_bend_mm``, ``stroke_smoothness_mm``) are chosen by the data
  (:mod:`factors.terms.smoothness`), so that the stroke term is a quadratic spline that bends where the data
  ask and is the quadratic where they do not.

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
# The statics' moment columns are per unit weight one metre off the platform origin, so that the four
# coefficients of a leg all come out in mm (docs/conditions.md, "Physics terms").
STATICS_ARM_MM = 1000.0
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
STATICS_COLUMNS: tuple[tuple[str, str], ...] = (("sw{}", "mm"), ("sx{}", "mm"), ("sy{}", "mm"), ("sz{}", "mm"))
THERMAL_COLUMNS: tuple[tuple[str, str], ...] = (("ta{}", "1/K"),)
PLATE_COLUMNS: tuple[tuple[str, str], ...] = (("tb{}", "1/K"), ("tp{}", "1/K"))
BACKLASH_COLUMNS: tuple[tuple[str, str], ...] = (("bk{}", "mm"),)
PITCH_COLUMNS: tuple[tuple[str, str], ...] = (("pa{}", "mm"), ("pb{}", "mm"))
STROKE_COLUMNS: tuple[tuple[str, str], ...] = (("sl{}", "mm"), ("sq{}", "mm"))
STROKE_KNOT_COLUMNS: tuple[tuple[str, str], ...] = (("sa{}", "mm"), ("sb{}", "mm"), ("sc{}", "mm"))
# Parameter groups, for priors and reports: column index within a leg block -> group name.
GROUP_OF_COLUMN = {
    "dp": "platform_joints_mm",
    "db": "base_joints_mm",
    "dl": "length_offsets_mm",
    "ds": "length_scales",
    "ga": "gravity_mm",
    "gb": "gravity_mm",
    "sw": "gravity_statics_mm",
    "sx": "gravity_statics_mm",
    "sy": "gravity_statics_mm",
    "sz": "gravity_statics_mm",
    "ta": "thermal_per_k",
    "tb": "thermal_plates_per_k",
    "tp": "thermal_plates_per_k",
    "bk": "backlash_mm",
    "pa": "pitch_mm",
    "pb": "pitch_mm",
    "sl": "stroke_mm",
    "sq": "stroke_mm",
    "sa": "stroke_bend_mm",
    "sb": "stroke_smoothness_mm",
    "sc": "stroke_smoothness_mm",
}
TERM_PREFIXES = {
    "gravity": ("ga", "gb"),
    "gravity-statics": ("sw", "sx", "sy", "sz"),
    "thermal": ("ta",),
    "thermal-plates": ("tb", "tp"),
    "backlash": ("bk",),
    "pitch": ("pa", "pb"),
    # sl only without ds (the scale errors are the linear part); sa, sb, sc with the spline part
    "stroke": ("sl", "sq", "sa", "sb", "sc"),
    "scale": ("ds",),  # the 48-parameter model's scale errors, tested like a term when --terms auto tries them
}
# leg terms: functions of the commands and their order, not of the conditions (kinematics.leg_terms)
LEG_TERMS = ("backlash", "pitch", "stroke")
# Columns every leg carries with one shared value (held equal across the legs by constraint rows)
SHARED_PREFIXES = ("tb", "tp")


@dataclass(frozen=True)
class ParameterLayout:
    """Which unknowns each leg carries.

    Attributes:
        scale_factors: the leg carries a length-scale error ``ds{i}`` (48-parameter model).
        gravity: the leg carries the gravity term's ``ga{i}``, ``gb{i}`` (mm).
        thermal: the leg carries the thermal term's ``ta{i}`` (1/K).
        statics: the leg carries the ``gravity-statics`` term's ``sw{i} .. sz{i}`` (mm); implies ``gravity``.
        plates: the leg carries the ``thermal-plates`` term's ``tb{i}``, ``tp{i}`` (1/K); implies ``thermal``.
        backlash: the leg carries the ``backlash`` leg term's ``bk{i}`` (mm).
        pitch: the leg carries the ``pitch`` leg term's ``pa{i}``, ``pb{i}`` (mm), at ``pitch_lead_mm``.
        stroke: the leg carries the ``stroke`` leg term's ``sq{i}`` (mm), over ``stroke_mm``.
        stroke_knots: the stroke term carries its spline part ``sa{i}``, ``sb{i}``, ``sc{i}`` (mm); implies
            ``stroke``.
        pitch_lead_mm: the screws' lead (mm) the pitch term's phase ``2 pi l / lead`` uses, or None.
        stroke_mm: ((min, max) mm per leg) the range the stroke term maps to -1..1, or None.
        (The two constants are the model's, not estimated: a layout read from parameter names lacks them
        until its Result's ``leg_terms`` block gives them.)
    """

    scale_factors: bool = False
    gravity: bool = False
    thermal: bool = False
    statics: bool = False
    plates: bool = False
    backlash: bool = False
    pitch: bool = False
    stroke: bool = False
    pitch_lead_mm: float | None = None
    stroke_mm: tuple[tuple[float, float], ...] | None = None
    stroke_knots: bool = False

    def __post_init__(self) -> None:
        if self.statics and not self.gravity:
            raise ValueError("statics: the gravity-statics term comes with the gravity term")
        if self.plates and not self.thermal:
            raise ValueError("plates: the thermal-plates term comes with the thermal term")
        if self.stroke_knots and not self.stroke:
            raise ValueError("stroke_knots: the stroke term's spline part comes with the stroke term")

    @classmethod
    def for_terms(
        cls,
        scale_factors: bool,
        terms: tuple[str, ...] | list[str],
        pitch_lead_mm: float | None = None,
        stroke_mm: tuple[tuple[float, float], ...] | None = None,
        stroke_knots: bool = False,
    ) -> ParameterLayout:
        """The layout of a model with ``terms`` (a subset of :data:`kinematics.conditions.TERMS` and
        :data:`LEG_TERMS`; ``gravity-statics`` brings ``gravity`` with it, ``thermal-plates`` ``thermal``), the
        pitch term at ``pitch_lead_mm`` and the stroke term over ``stroke_mm``, with its spline part when
        ``stroke_knots`` (kept only with their terms)."""
        statics, plates = "gravity-statics" in terms, "thermal-plates" in terms
        gravity, thermal = "gravity" in terms or statics, "thermal" in terms or plates
        pitch, stroke = "pitch" in terms, "stroke" in terms
        return cls(
            scale_factors,
            gravity,
            thermal,
            statics,
            plates,
            backlash="backlash" in terms,
            pitch=pitch,
            stroke=stroke,
            pitch_lead_mm=pitch_lead_mm if pitch else None,
            stroke_mm=stroke_mm if stroke else None,
            stroke_knots=stroke_knots and stroke,
        )

    @property
    def terms(self) -> tuple[str, ...]:
        """The condition terms this layout carries."""
        on = (
            ("gravity", self.gravity),
            ("gravity-statics", self.statics),
            ("thermal", self.thermal),
            ("thermal-plates", self.plates),
        )
        return tuple(t for t, present in on if present)

    @property
    def leg_terms(self) -> tuple[str, ...]:
        """The leg terms this layout carries (:data:`LEG_TERMS`; no conditions needed)."""
        on = {"backlash": self.backlash, "pitch": self.pitch, "stroke": self.stroke}
        return tuple(t for t in LEG_TERMS if on[t])

    @property
    def model_terms(self) -> tuple[str, ...]:
        """Every term of the model, condition terms then leg terms: what the term tests test."""
        return self.terms + self.leg_terms

    @property
    def pose_dependent(self) -> bool:
        """Whether a term's features depend on the pose (``gravity-statics``, ``thermal-plates``)."""
        return self.statics or self.plates

    @property
    def static(self) -> ParameterLayout:
        """The layout without condition or leg terms (42 or 48 parameters: what a Geometry holds)."""
        return ParameterLayout(self.scale_factors)

    @property
    def columns(self) -> tuple[tuple[str, str], ...]:
        """(name pattern, unit) of each column of a leg block, in order."""
        return (
            KINEMATIC_COLUMNS
            + (SCALE_COLUMNS if self.scale_factors else ())
            + (GRAVITY_COLUMNS if self.gravity else ())
            + (STATICS_COLUMNS if self.statics else ())
            + (THERMAL_COLUMNS if self.thermal else ())
            + (PLATE_COLUMNS if self.plates else ())
            + (BACKLASH_COLUMNS if self.backlash else ())
            + (PITCH_COLUMNS if self.pitch else ())
            + ((STROKE_COLUMNS[1:] if self.scale_factors else STROKE_COLUMNS) if self.stroke else ())
            + (STROKE_KNOT_COLUMNS if self.stroke_knots else ())
        )

    def prefixes(self, term: str) -> tuple[str, ...]:
        """The column prefixes of ``term`` this layout carries (``stroke``: ``sl``, ``sq``; ``sq`` alone with the
        scale errors; then ``sa``, ``sb``, ``sc`` with the spline part)."""
        present = {pattern[:2] for pattern, _ in self.columns}
        return tuple(p for p in TERM_PREFIXES[term] if p in present)

    def leg_term_columns(self) -> list[int]:
        """Indices within a leg block of the leg terms' columns, in :func:`kinematics.leg_terms.leg_basis`'s
        order (backlash, pitch sine and cosine, stroke linear (without ``ds``), square and spline part)."""
        return [self.column(p) for t in self.leg_terms for p in self.prefixes(t)]

    @property
    def per_leg(self) -> int:
        """Parameters per leg (7, or 8 with the scale error)."""
        return len(self.columns)

    @property
    def n_params(self) -> int:
        """Total number of parameters (6 legs times ``per_leg``)."""
        return N_LEGS * self.per_leg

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

    def static_indices(self) -> np.ndarray:
        """(n_static,) indices of the static parameters (kinematic and ``ds``) in a full vector."""
        k = self.static.per_leg
        return np.array([self.per_leg * i + j for i in range(N_LEGS) for j in range(k)])

    def static_part(self, theta: np.ndarray) -> np.ndarray:
        """(42 or 48,) the static parameters of a full (n_params,) vector (what ``Geometry.with_parameters`` takes)."""
        return np.asarray(theta, dtype=float)[self.static_indices()]

    def term_indices(self, term: str) -> np.ndarray:
        """Indices in a full vector of one condition term's parameters (``"gravity"``: 12, ``"gravity-statics"``:
        24, ``"thermal"``: 6)."""
        cols = [self.column(p) for p in self.prefixes(term)]
        return np.array([self.per_leg * i + c for i in range(N_LEGS) for c in cols])

    def term_dof(self, term: str) -> int:
        """Free parameters of one term: its columns times the legs, once for a shared column."""
        return sum(1 if p in SHARED_PREFIXES else N_LEGS for p in self.prefixes(term))

    def shared_constraints(self) -> np.ndarray | None:
        """(r, n_params) rows ``x_{i+1} - x_i`` of every shared column (zero when the legs agree), or None."""
        shared = [self.column(p) for p in SHARED_PREFIXES if any(c.startswith(p) for c, _ in self.columns)]
        if not shared:
            return None
        C = np.zeros((len(shared) * (N_LEGS - 1), self.n_params))
        for r, (c, i) in enumerate((c, i) for c in shared for i in range(N_LEGS - 1)):
            C[r, self.per_leg * i + c] = -1.0
            C[r, self.per_leg * (i + 1) + c] = 1.0
        return C

    def payload_constraints(self, payload) -> np.ndarray | None:
        """(18, n_params) rows ``s_j,i - (c_j / 1 m) s_w,i`` (j = x, y, z) of a declared payload's centre of mass
        c (platform frame, :class:`kinematics.payload.Payload`): with them each leg's four statics coefficients
        are one, ``-c_i m g [1, c / 1 m]``; None without the statics columns or a payload."""
        if not self.statics or payload is None:
            return None
        C = np.zeros((3 * N_LEGS, self.n_params))
        w = self.column("sw")
        for i in range(N_LEGS):
            for j in range(3):
                C[3 * i + j, self.per_leg * i + w + 1 + j] = 1.0
                C[3 * i + j, self.per_leg * i + w] = -payload.center_of_mass_mm[j] / STATICS_ARM_MM
        return C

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
    flags = (False, True)
    return tuple(
        ParameterLayout(s, g or st, t or pl, st, pl, bk, pi, sq, stroke_knots=sk)
        for g in flags
        for st in flags
        for t in flags
        for pl in flags
        for s in flags
        for bk in flags
        for pi in flags
        for sq in flags
        for sk in flags
        if not (st and not g) and not (pl and not t) and not (sk and not sq)
    )
