"""Leg terms: leg-length errors of the actuators that follow each leg's command, not the conditions.

Each term adds to leg i's geometric length (mm; docs/estimator.md, "Leg-space terms") a sum of
known functions of the command ``l_i`` (mm) and its order, times unknown coefficients:

* ``backlash`` (``bk{i}``): ``k_i d_i``, ``d_i`` the approach direction (:mod:`kinematics.backlash`);
* ``pitch`` (``pa{i}``, ``pb{i}``): ``a_i sin(2 pi l_i / lead) + b_i cos(2 pi l_i / lead)``, a lead screw's
  periodic error at the declared lead (``ParameterLayout.pitch_lead_mm``);
* ``stroke`` (``sl{i}``, ``sq{i}``): ``e_i u_i + c_i u_i^2``, ``u_i`` the command mapped to -1..1 over the
  leg's stroke (``ParameterLayout.stroke_mm``: the declared stroke, else the calibration's commanded range),
  a smooth error of the encoder or the screw over the stroke, a quadratic whose vertex may sit anywhere (its
  constant is ``dl{i}``'s; with the scale errors ``ds{i}`` the linear part is theirs and ``sl{i}`` is absent);
  with its spline part (``sa{i}``, ``sb{i}``, ``sc{i}``) also ``+ sum_k w_ik (u_i - k)_+^2`` over the knots
  :data:`STROKE_KNOTS`, a quadratic spline whose curvature may change at each knot by what the smoothness
  prior allows (docs/estimator.md, "Leg-space terms").

:func:`leg_basis` gives the columns ``B`` (N, 6, q) in the order of
:meth:`kinematics.parameters.ParameterLayout.leg_term_columns`, so that the length change is
``sum_j B[n, i, j] theta_i[col_j]``. A command for a pose solves ``l = static - B(l) c / s`` (a fixed
point: ``B`` moves by micrometres per micrometre of command); :class:`LegCorrection` makes them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from kinematics.backlash import APPROACHES, DEFAULT_APPROACH, approach_signs, directions_for
from kinematics.errors import InputError
from kinematics.parameters import N_LEGS, ParameterLayout

# rounds of the fixed point l = static - B(l) c / s: the pitch term's slope is 2 pi a / lead (~0.04 at 0.03 mm
# and a 5 mm lead), so each round shrinks the error ~25x: five take it far below a nanometre
FIXED_POINT_ROUNDS = 5
# a leg commanded over less than twice this (mm) gets this half range: its stroke term is then weakly determined
MIN_STROKE_HALF_RANGE_MM = 0.5
# the stroke term's spline knots on u (-1..1 over the stroke): the curve is a quadratic on each quarter
STROKE_KNOTS = (-0.5, 0.0, 0.5)
# the knots' changes of curvature in orthonormal coordinates (columns): their mean, their trend, their bend; the
# mean alone is an S-curve like u^3, which the data fix well, the differences are what a smoothness prior holds
STROKE_KNOT_COORDINATES = np.array(
    [[1.0 / np.sqrt(3), 1.0 / np.sqrt(2), 1.0 / np.sqrt(6)], [1.0 / np.sqrt(3), 0.0, -2.0 / np.sqrt(6)],
     [1.0 / np.sqrt(3), -1.0 / np.sqrt(2), 1.0 / np.sqrt(6)]]
)  # fmt: skip
# estimate keys of the Result's leg_terms block: term -> (key, columns per leg; the stroke term's with its spline)
ESTIMATE_KEYS = {"backlash": ("backlash_mm", (1,)), "pitch": ("pitch_mm", (2,)), "stroke": ("stroke_mm", (2, 5))}


def stroke_position(layout: ParameterLayout, commands: np.ndarray) -> np.ndarray:
    """(..., 6) the commands (..., 6) mm mapped to -1..1 over ``layout.stroke_mm`` (each leg's [min, max])."""
    if layout.stroke_mm is None:
        raise ValueError("stroke_mm: the stroke term needs the range it curves over")
    stroke = np.asarray(layout.stroke_mm, dtype=float)
    return (commands - stroke.mean(axis=1)) / (0.5 * (stroke[:, 1] - stroke[:, 0]))


def leg_basis(layout: ParameterLayout, commands: np.ndarray, approach: np.ndarray | None = None) -> np.ndarray | None:
    """(..., 6, q) the leg terms' columns (module docstring) of commands (..., 6) mm, or None without leg terms.

    ``approach`` (..., 6): each leg's approach direction (+1, -1, 0), required with the backlash term.
    """
    if not layout.leg_terms:
        return None
    commands = np.asarray(commands, dtype=float)
    parts = []
    if layout.backlash:
        if approach is None:
            raise ValueError("approach: the backlash term needs each sample's approach directions")
        parts.append(np.asarray(approach, dtype=float))
    if layout.pitch:
        if layout.pitch_lead_mm is None:
            raise ValueError("pitch_lead_mm: the pitch term needs the screws' lead")
        phase = 2 * np.pi * commands / layout.pitch_lead_mm
        parts += [np.sin(phase), np.cos(phase)]
    if layout.stroke:
        u = stroke_position(layout, commands)
        parts += [u**2] if layout.scale_factors else [u, u**2]
        if layout.stroke_knots:
            parts += list(np.moveaxis(stroke_knot_basis(u), -1, 0))
    return np.stack(parts, axis=-1)


def stroke_knot_basis(u: np.ndarray) -> np.ndarray:
    """(..., 3) the stroke term's spline columns of ``u`` (...) (the commands over the stroke, -1..1): the
    truncated squares ``(u - k)_+^2`` at :data:`STROKE_KNOTS` times :data:`STROKE_KNOT_COORDINATES` (the changes'
    common part, then their two differences)."""
    u = np.asarray(u, dtype=float)[..., None]
    return (np.maximum(u - np.asarray(STROKE_KNOTS), 0.0) ** 2) @ STROKE_KNOT_COORDINATES


def basis_of_targets(layout: ParameterLayout, model, targets: np.ndarray) -> np.ndarray | None:
    """(N, 6, q) the leg terms' columns of targets (N, 6; mm, rad) commanded by ``model`` (a Geometry: its
    commands without the leg terms, which move them by micrometres) in the order given (the backlash term's
    ``sequence``, the first counted 0): what a prediction over targets assumes; None without leg terms."""
    if not layout.leg_terms:
        return None
    from kinematics.inverse import leg_lengths

    commands = leg_lengths(model, np.atleast_2d(targets))
    return leg_basis(layout, commands, approach_signs(commands) if layout.backlash else None)


def stroke_range(stroke_mm: np.ndarray | None, commands: np.ndarray) -> tuple[tuple[float, float], ...]:
    """The stroke term's range: the declared stroke ``stroke_mm`` (6, 2) mm, else the range of ``commands`` (N, 6)
    mm, the calibration's (a leg commanded over less than 1 mm gets 1 mm: :data:`MIN_STROKE_HALF_RANGE_MM`)."""
    if stroke_mm is not None:
        return tuple((float(lo), float(hi)) for lo, hi in np.asarray(stroke_mm, dtype=float))
    low, high = np.min(commands, axis=0), np.max(commands, axis=0)
    middle, half = 0.5 * (low + high), np.maximum(0.5 * (high - low), MIN_STROKE_HALF_RANGE_MM)
    return tuple((float(m - h), float(m + h)) for m, h in zip(middle, half, strict=True))


@dataclass(frozen=True)
class LegCorrection:
    """A calibrated model's leg terms and how the control software approaches its targets.

    Attributes:
        layout: the model's layout (its leg terms and their constants).
        coefficients: (6, q) mm, each leg's coefficients in :func:`leg_basis`'s order.
        approach: one of :data:`kinematics.backlash.APPROACHES` (what the backlash term needs).
        previous: (6,) mm the legs' commands before the first target (``sequence``), or None (the first counts 0).
    """

    layout: ParameterLayout
    coefficients: np.ndarray
    approach: str = DEFAULT_APPROACH
    previous: np.ndarray | None = None

    @classmethod
    def of(cls, layout: ParameterLayout, theta: np.ndarray, approach: str = DEFAULT_APPROACH, previous=None):
        """The correction of a model's full parameter vector ``theta`` (n_params,) with ``layout``, or None (in
        the 42-parameter layout's columns: a 48-parameter model's stroke term has a zero linear part, its ``ds``
        being applied by the Geometry)."""
        if not layout.leg_terms:
            return None
        canonical = ParameterLayout.for_terms(
            False, layout.leg_terms, layout.pitch_lead_mm, layout.stroke_mm, layout.stroke_knots
        )
        blocks = layout.blocks(theta)
        columns = [
            blocks[:, layout.column(p)] if p in layout.prefixes(t) else np.zeros(N_LEGS)
            for t in canonical.leg_terms
            for p in canonical.prefixes(t)
        ]
        return cls(canonical, np.stack(columns, axis=1), approach, previous)

    def _directions(self, legs: np.ndarray) -> np.ndarray | None:
        return directions_for(legs, self.approach, self.previous) if self.layout.backlash else None

    def _change(self, legs: np.ndarray, directions: np.ndarray | None, length_scales: np.ndarray) -> np.ndarray:
        """(N, 6) mm of command: ``B(legs) c / s``."""
        B = leg_basis(self.layout, legs, directions)
        return np.einsum("nij,ij->ni", B, self.coefficients) / np.asarray(length_scales, dtype=float)

    def commands(self, static: np.ndarray, length_scales: np.ndarray) -> np.ndarray:
        """(N, 6) mm the commands for targets whose commands without the leg terms are ``static`` (N, 6) mm (the
        fixed point of the module docstring; the approach directions are those of ``static``, which differ from
        the commands' by micrometres)."""
        static = np.atleast_2d(np.asarray(static, dtype=float))
        directions = self._directions(static)
        commands = static
        for _ in range(FIXED_POINT_ROUNDS if (self.layout.pitch or self.layout.stroke) else 1):
            commands = static - self._change(commands, directions, length_scales)
        return commands

    def static(self, commands: np.ndarray, length_scales: np.ndarray) -> np.ndarray:
        """(N, 6) mm the commands without the leg terms equivalent to ``commands`` (N, 6) mm sent in order: the
        inverse of :meth:`commands`."""
        commands = np.atleast_2d(np.asarray(commands, dtype=float))
        return commands + self._change(commands, self._directions(commands), length_scales)

    def estimates(self) -> dict[str, Any]:
        """The coefficients by the Result's keys (``backlash_mm`` (6,), ``pitch_mm`` (6, 2) sine and cosine,
        ``stroke_mm`` (6, 2) of ``u`` and ``u^2``, or (6, 5) with the spline part's three after them)."""
        out, first = {}, 0
        for term in self.layout.leg_terms:
            key, q = ESTIMATE_KEYS[term][0], len(self.layout.prefixes(term))
            block = self.coefficients[:, first : first + q]
            out[key] = (block[:, 0] if q == 1 else block).tolist()
            first += q
        return out

    def note(self) -> dict[str, Any]:
        """The answer's ``leg_terms`` block: the terms, the approach the commands assume, the coefficients."""
        said = {
            "sequence": "each leg approaching from its previous command, the rows in the order given"
            + (" (the first from previous_leg_lengths)" if self.previous is not None else " (the first counted 0)"),
            "below": "every leg moving up to its command (from below)",
            "above": "every leg moving down to its command (from above)",
            "none": "the play's middle: no approach direction assumed",
        }[self.approach]
        terms = ", ".join(self.layout.leg_terms)
        text = f"commands include the calibrated leg terms ({terms})"
        if self.layout.backlash:
            text += f"; the backlash for {said}"
        if self.layout.pitch:
            text += f"; the pitch at a lead of {self.layout.pitch_lead_mm:g} mm"
        return {
            "terms": list(self.layout.leg_terms),
            "approach": self.approach,
            **self.estimates(),
            "note": text,
        }

    @classmethod
    def from_result_block(
        cls, block: Any, approach: str = DEFAULT_APPROACH, previous: np.ndarray | None = None
    ) -> LegCorrection | None:
        """The correction of a Result document's ``leg_terms`` block (None without leg-term estimates).

        Raises:
            InputError: naming the field when an estimate or a constant is malformed, or the approach unknown.
        """
        if approach not in APPROACHES:
            raise InputError("approach", f"expected one of {', '.join(APPROACHES)}, got {approach!r}")
        block = block if isinstance(block, dict) else {}
        estimates = block.get("estimates") or {}
        terms = [t for t in ESTIMATE_KEYS if estimates.get(ESTIMATE_KEYS[t][0]) is not None]
        if not terms:
            return None
        columns = []
        for term in terms:
            key, sizes = ESTIMATE_KEYS[term]
            values = np.asarray(estimates[key], dtype=float)
            shapes = [(N_LEGS,) if q == 1 else (N_LEGS, q) for q in sizes]
            if values.shape not in shapes or not np.all(np.isfinite(values)):
                expected = " or ".join(f"{N_LEGS} x {q}" for q in sizes)
                raise InputError(f"leg_terms.estimates.{key}", f"expected {expected} finite numbers (mm)")
            columns.append(values.reshape(N_LEGS, -1))
        knots = "stroke" in terms and columns[terms.index("stroke")].shape[1] == max(ESTIMATE_KEYS["stroke"][1])
        layout = ParameterLayout.for_terms(False, terms, *_constants(block, terms), stroke_knots=knots)
        if previous is not None:
            previous = np.asarray(previous, dtype=float)
            if previous.shape != (N_LEGS,) or not np.all(np.isfinite(previous)):
                raise InputError("previous_leg_lengths", "expected 6 finite leg lengths (mm)")
        return cls(layout, np.concatenate(columns, axis=1), approach, previous)


def _constants(block: dict, terms: list[str]) -> tuple[float | None, tuple | None]:
    """(pitch lead mm, stroke range) of a ``leg_terms`` block, checked for the terms that need them."""
    lead, stroke = block.get("pitch_lead_mm"), block.get("stroke_range_mm")
    if "pitch" in terms and not (isinstance(lead, int | float) and lead > 0):
        raise InputError("leg_terms.pitch_lead_mm", "expected the pitch term's lead, a positive number (mm)")
    if "stroke" in terms:
        arr = np.asarray(stroke if stroke is not None else [], dtype=float)
        if arr.shape != (N_LEGS, 2) or not np.all(arr[:, 1] > arr[:, 0]):
            raise InputError("leg_terms.stroke_range_mm", "expected 6 [min, max] ranges with min < max (mm)")
        stroke = tuple((float(lo), float(hi)) for lo, hi in arr)
    return (float(lead) if "pitch" in terms else None), (stroke if "stroke" in terms else None)
