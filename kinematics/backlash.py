"""The ``backlash`` leg term: a leg's length depends on the side its command was approached from.

A lead screw's nut has play: after a leg moves up it sits a little short of (or past) where
it sits after moving down to the same command. The model (docs/estimator.md, "Leg-space
terms") adds ``k_i d_i`` (mm) to leg i's geometric length, ``d_i`` the *approach direction*
of the command: +1 when the leg's command grew since the previous command, -1 when it
shrank, 0 when it is unchanged or there is no previous command (a session's first sample:
the play's middle, as good a guess as any). In a calibration, the samples of each session
are taken to be in the order their commands were sent (the calibration's convention,
:func:`approach_signs`).

A command for a pose then depends on where the leg comes from: ``l_i = static_i - k_i d_i /
s_i``. :data:`APPROACHES` names what the control software does:

* ``sequence``: the targets are commanded in the order given, each leg approaching from its
  previous command (the first target from ``previous`` commands when given, else counted 0);
  the calibration's own convention, the default;
* ``below`` / ``above``: every leg reaches each target moving up (from below) or down (the
  control software overshoots and comes back, so the direction is known);
* ``none``: the play's middle (``d = 0``), for tables without an order.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from kinematics.errors import InputError

APPROACHES = ("sequence", "below", "above", "none")
DEFAULT_APPROACH = "sequence"
# the sign of a change smaller than this (mm) is taken as no change: a leg not commanded to move
UNCHANGED_MM = 1e-9


def approach_signs(leg_lengths: np.ndarray, slices: Sequence[np.ndarray] | None = None) -> np.ndarray:
    """(N, 6) each leg's approach direction (+1, -1 or 0) of commands ``leg_lengths`` (N, 6) mm sent in order.

    ``slices``: the sample indices of each session (each starts afresh, its first sample 0); default one session.
    """
    legs = np.asarray(leg_lengths, dtype=float)
    out = np.zeros_like(legs)
    for rows in [np.arange(legs.shape[0])] if slices is None else slices:
        change = np.diff(legs[rows], axis=0)
        out[rows[1:]] = np.where(np.abs(change) > UNCHANGED_MM, np.sign(change), 0.0)
    return out


def directions_for(
    static: np.ndarray, approach: str = DEFAULT_APPROACH, previous: np.ndarray | None = None
) -> np.ndarray:
    """(N, 6) approach directions of commands near ``static`` (N, 6) mm under ``approach`` (module docstring);
    ``previous`` (6,) mm the legs' commands before the first target (``sequence`` only)."""
    static = np.atleast_2d(np.asarray(static, dtype=float))
    if approach == "below":
        return np.ones_like(static)
    if approach == "above":
        return -np.ones_like(static)
    if approach == "none":
        return np.zeros_like(static)
    if approach != "sequence":
        raise InputError("approach", f"expected one of {', '.join(APPROACHES)}, got {approach!r}")
    if previous is None:
        return approach_signs(static)
    return approach_signs(np.vstack([np.asarray(previous, dtype=float).reshape(1, -1), static]))[1:]


def backlash_commands(
    static: np.ndarray,
    backlash_mm: np.ndarray,
    length_scales: np.ndarray,
    approach: str = DEFAULT_APPROACH,
    previous: np.ndarray | None = None,
) -> np.ndarray:
    """(N, 6) mm the commands that put legs with backlash ``k`` (6,) mm where ``static`` (N, 6) mm puts legs
    without: ``static - k d / s``, ``d`` by :func:`directions_for` (a command moves by ``k / s``, micrometres,
    far less than any move between targets: the directions of ``static`` are the commands')."""
    return _shifted(static, -1.0, backlash_mm, length_scales, approach, previous)


def static_from_backlash(
    commands: np.ndarray,
    backlash_mm: np.ndarray,
    length_scales: np.ndarray,
    approach: str = DEFAULT_APPROACH,
    previous: np.ndarray | None = None,
) -> np.ndarray:
    """(N, 6) mm the commands without backlash equivalent to ``commands`` (N, 6) mm sent under ``approach``:
    the inverse of :func:`backlash_commands`."""
    return _shifted(commands, 1.0, backlash_mm, length_scales, approach, previous)


def _shifted(legs, sign: float, backlash_mm, length_scales, approach: str, previous) -> np.ndarray:
    """``legs + sign k d / s`` (N, 6) mm, ``d`` the approach directions of ``legs`` (N, 6) mm."""
    d = directions_for(legs, approach, previous)
    k = np.asarray(backlash_mm, dtype=float) / np.asarray(length_scales, dtype=float)
    return np.atleast_2d(legs) + sign * d * k


def with_backlash(
    commands: np.ndarray, backlash_mm: np.ndarray | None, length_scales: np.ndarray, approach: str = DEFAULT_APPROACH
) -> np.ndarray:
    """(N, 6) mm ``commands`` (N, 6) mm of a model without backlash, with a calibrated backlash ``k`` (6,) mm
    (``result.backlash_mm``; None: ``commands`` as they are) under ``approach``."""
    if backlash_mm is None:
        return np.atleast_2d(commands)
    return backlash_commands(commands, backlash_mm, length_scales, approach)


def sequence_approach(geometry, poses: np.ndarray) -> np.ndarray:
    """(N, 6) the approach directions of ``geometry``'s commands for ``poses`` (N, 6; mm, rad) sent in the order
    given (``sequence``, the first 0): what a prediction over targets assumes of the backlash term."""
    from kinematics.inverse import leg_lengths

    return approach_signs(leg_lengths(geometry, np.atleast_2d(poses)))


@dataclass(frozen=True)
class Backlash:
    """A calibrated backlash term and how the control software approaches its targets (module docstring).

    Attributes:
        coefficients_mm: (6,) ``k_i`` mm (a Result's ``leg_terms.estimates.backlash_mm``).
        approach: one of :data:`APPROACHES`.
        previous: (6,) mm the legs' commands before the first target (``sequence``), or None (the first counts 0).
    """

    coefficients_mm: np.ndarray
    approach: str = DEFAULT_APPROACH
    previous: np.ndarray | None = None

    def commands(self, static: np.ndarray, length_scales: np.ndarray) -> np.ndarray:
        """(N, 6) mm the commands for targets whose commands without backlash are ``static`` (N, 6) mm."""
        return backlash_commands(static, self.coefficients_mm, length_scales, self.approach, self.previous)

    def static(self, commands: np.ndarray, length_scales: np.ndarray) -> np.ndarray:
        """(N, 6) mm the commands without backlash equivalent to ``commands`` (N, 6) mm sent in order."""
        return static_from_backlash(commands, self.coefficients_mm, length_scales, self.approach, self.previous)

    def note(self) -> dict[str, Any]:
        """The answer's ``backlash`` block: the approach the commands assume, the coefficients, in words."""
        said = {
            "sequence": "each leg approaching from its previous command, the rows in the order given"
            + (" (the first from previous_leg_lengths)" if self.previous is not None else " (the first counted 0)"),
            "below": "every leg moving up to its command (from below)",
            "above": "every leg moving down to its command (from above)",
            "none": "the play's middle: no approach direction assumed",
        }[self.approach]
        largest = float(np.max(np.abs(self.coefficients_mm)))
        return {
            "approach": self.approach,
            "backlash_mm": np.asarray(self.coefficients_mm, dtype=float).tolist(),
            "note": f"commands include the calibrated backlash (up to {largest:.3g} mm per leg) for {said}",
        }

    @classmethod
    def from_result_block(
        cls, block: Any, approach: str = DEFAULT_APPROACH, previous: np.ndarray | None = None
    ) -> Backlash | None:
        """The term of a Result's ``leg_terms`` block (None without a backlash estimate).

        Raises:
            InputError: naming the field when the estimate is malformed or the approach unknown.
        """
        if approach not in APPROACHES:
            raise InputError("approach", f"expected one of {', '.join(APPROACHES)}, got {approach!r}")
        estimates = (block or {}).get("estimates") or {}
        if estimates.get("backlash_mm") is None:
            return None
        k = np.asarray(estimates["backlash_mm"], dtype=float)
        if k.shape != (6,) or not np.all(np.isfinite(k)):
            raise InputError("leg_terms.estimates.backlash_mm", "expected 6 finite numbers (mm)")
        if previous is not None:
            previous = np.asarray(previous, dtype=float)
            if previous.shape != (6,) or not np.all(np.isfinite(previous)):
                raise InputError("previous_leg_lengths", "expected 6 finite leg lengths (mm)")
        return cls(k, approach, previous)
