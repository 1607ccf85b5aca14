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
s_i`` (:class:`kinematics.leg_terms.LegCorrection`). :data:`APPROACHES` names what the control software does:

* ``sequence``: the targets are commanded in the order given, each leg approaching from its
  previous command (the first target from ``previous`` commands when given, else counted 0);
  the calibration's own convention, the default;
* ``below`` / ``above``: every leg reaches each target moving up (from below) or down (the
  control software overshoots and comes back, so the direction is known);
* ``none``: the play's middle (``d = 0``), for tables without an order.
"""

from __future__ import annotations

from collections.abc import Sequence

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
