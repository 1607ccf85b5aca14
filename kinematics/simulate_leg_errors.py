"""Actuator errors in leg space, applied to a simulated session: machines the model does not describe.

A real hexapod's legs are not the ideal length a command gives: a lead screw has
play (backlash) and a periodic pitch error, an encoder a scale error and a
nonlinearity over the stroke, and legs warm up during a session. Here a session
simulated from the true legs ``l`` (N, 6) mm, commanded in sample order, reports
the legs the control software commanded, ``l - e(l)``: the machine at command
``c`` has the physical length ``c + e``. Each kind's ``e`` (mm):

* ``backlash``: ``size`` times the sign of each leg's commanded change since the previous
  sample (0 for the first sample and unchanged legs); a play in the leg's nut (:func:`play_reached`, what the
  mismatch simulator and simulated campaigns use) is this with ``-size``, but for moves smaller than the play;
* ``pitch``: ``size sin(2 pi l / lead_mm + phase_i)``, a random phase per leg;
* ``stroke``: ``size u^2``, ``u`` the leg's length over its stroke mapped to -1..1 (the declared stroke when
  given, else :func:`workspace_stroke`; :meth:`ActuatorError.error` alone takes the commands' own range);
* ``stroke-cubic``: ``size u^3`` over the same range, a nonlinearity no quadratic describes (an S-curve);
* ``scale``: ``size`` (relative, e.g. 4e-4 for 400 ppm) times ``l`` on one leg (``leg``, 0-based);
* ``warming``: the legs' steel (nominal ``alpha`` 1/K) warming by ``size`` K from the first sample
  to the last, ``alpha size t L_i`` with ``t`` 0..1 and ``L_i = l_i + length_offsets_i`` (with ``over_commands``:
  ``t`` rises by ``1 / over_commands`` per command and stays at 1, a rate that does not depend on how many
  commands follow: what a campaign, which sends its commands a batch at a time, needs).

One error of a kind and size is an :class:`ActuatorError`; a truth file's ``actuator_errors``
(``subcal campaign run --simulate``, docs/live-campaign.md) are read by :func:`parse_actuator_errors`.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from kinematics.errors import InputError, unknown_fields
from kinematics.geometry import N_LEGS, Geometry, workspace_for
from kinematics.leg_terms import stroke_range as model_stroke_range
from kinematics.materials import MATERIALS
from kinematics.session import Session

LEG_ERROR_KINDS = ("backlash", "pitch", "stroke", "stroke-cubic", "scale", "warming")
STROKE_KINDS = {"stroke": 2, "stroke-cubic": 3}  # kind -> the power of u


def play_reached(commands: np.ndarray, play: float) -> np.ndarray:
    """(N, 6) mm the lengths of legs with a play of ``+-play`` mm in their nuts, driven by ``commands`` (N, 6) mm in
    order: a leg moves only when pushed, ``p_n = clip(p_{n-1}, c_n - play, c_n + play)``, the first at its
    command (so after a move a leg lags its command by ``play``)."""
    p = np.array(commands, dtype=float)
    for n in range(1, p.shape[0]):
        p[n] = np.clip(p[n - 1], commands[n] - play, commands[n] + play)
    return p


def play_commands(lengths: np.ndarray, play: float) -> np.ndarray:
    """(N, 6) mm the commands that drive legs with play (:func:`play_reached`) to ``lengths`` (N, 6) mm in order:
    each leg overshot by ``play`` in the direction it moves (the inverse of :func:`play_reached`)."""
    lengths = np.asarray(lengths, dtype=float)
    commands = lengths.copy()
    commands[1:] += play * np.sign(np.diff(lengths, axis=0))
    return commands


def with_leg_error(
    session: Session, kind: str, size: float, stroke: np.ndarray | None = None, **kwargs: Any
) -> Session:
    """``session`` reporting the commands of a machine with the actuator error ``kind`` (module docstring;
    ``stroke`` (6, 2) mm the range the ``stroke`` kind curves over, default the declared stroke, else the
    session's own legs; ``kwargs``: the other fields of :class:`ActuatorError`). A caller that commands other
    legs on the same machine passes the same ``stroke`` to :meth:`ActuatorError.error` (:func:`stroke_range`)."""
    stroke = stroke_range(session.geometry, session.leg_lengths) if stroke is None else stroke
    e = ActuatorError(kind=kind, size=size, **kwargs).error(session.leg_lengths, session.geometry, stroke)
    return replace(session, leg_lengths=session.leg_lengths - e)


def workspace_stroke(geometry: Geometry) -> np.ndarray:
    """(6, 2) mm [min, max] per leg of the nominal's commands at the corners of ``geometry``'s workspace
    (:func:`kinematics.geometry.workspace_for`): the range a stroke error of a machine that declares no stroke
    curves over."""
    from kinematics.inverse import leg_lengths

    low, high = workspace_for(geometry).bounds(geometry.home_pose)
    corners = np.array(np.meshgrid(*np.stack([low, high], axis=1))).reshape(6, -1).T
    legs = leg_lengths(geometry, corners)
    return np.stack([legs.min(axis=0), legs.max(axis=0)], axis=1)


def stroke_range(geometry: Geometry, legs: np.ndarray) -> np.ndarray:
    """(6, 2) mm [min, max] per leg: ``geometry``'s declared stroke, else the range of ``legs`` (N, 6) mm: the
    range the model's stroke term takes (:func:`kinematics.leg_terms.stroke_range`), as an array."""
    return np.asarray(model_stroke_range(geometry.stroke_mm, np.asarray(legs, dtype=float)), dtype=float)


# the unit of each kind's size, as documents give it
SIZE_UNITS = {
    "backlash": "mm",
    "pitch": "mm",
    "stroke": "mm",
    "stroke-cubic": "mm",
    "scale": "relative, 4e-4 = 400 ppm",
    "warming": "K",
}
ACTUATOR_ERROR_FIELDS = ("kind", "size", "lead_mm", "leg", "over_commands")
WARMING_COMMANDS = 100  # a truth file's warming: reached after this many commands unless it says


@dataclass(frozen=True, kw_only=True)
class ActuatorError:
    """One actuator error of a simulated machine (module docstring).

    Attributes:
        kind: one of :data:`LEG_ERROR_KINDS`; size: its size (:data:`SIZE_UNITS`).
        lead_mm: the screw's lead (``pitch``, mm); leg: the leg (``scale``, 0-based); seed: the pitch's phases.
        over_commands: ``warming``: the commands over which the legs warm by ``size`` (None: the sequence's own).
    """

    kind: str
    size: float
    lead_mm: float = 5.0
    leg: int = 0
    seed: int = 0
    over_commands: int | None = None

    def physical(self, commands: np.ndarray, geometry: Geometry, stroke: np.ndarray | None = None) -> np.ndarray:
        """(N, 6) mm the legs' lengths for ``commands`` (N, 6) mm sent in this order (``backlash``: a play of
        ``+-size``, :func:`play_reached`; the others ``c + e(c)``, the stroke error over ``stroke`` (6, 2) mm,
        default the declared stroke, else :func:`workspace_stroke`: one machine whatever commands are sent)."""
        if self.kind == "backlash":
            return play_reached(commands, self.size)
        if stroke is None and self.kind in STROKE_KINDS:
            stroke = geometry.stroke_mm if geometry.stroke_mm is not None else workspace_stroke(geometry)
        return commands + self.error(commands, geometry, stroke)

    def error(self, legs: np.ndarray, geometry: Geometry, stroke: np.ndarray | None = None) -> np.ndarray:
        """(N, 6) the error ``e`` (mm) of legs ``legs`` (N, 6) mm commanded in order (module docstring; ``backlash``
        as the sign of each leg's change); ``stroke`` (6, 2) mm [min, max] per leg for the ``stroke`` kind
        (default: the legs' own range)."""
        legs, size = np.asarray(legs, dtype=float), self.size
        if self.kind == "backlash":
            signs = np.zeros_like(legs)
            signs[1:] = np.sign(np.diff(legs, axis=0))
            return size * signs
        if self.kind == "pitch":
            phase = np.random.default_rng(self.seed).uniform(0, 2 * np.pi, legs.shape[1])
            return size * np.sin(2 * np.pi * legs / self.lead_mm + phase)
        if self.kind in STROKE_KINDS:
            low, high = (legs.min(axis=0), legs.max(axis=0)) if stroke is None else (stroke[:, 0], stroke[:, 1])
            u = (legs - 0.5 * (low + high)) / np.maximum(0.5 * (high - low), 1e-9)
            return size * u ** STROKE_KINDS[self.kind]
        if self.kind == "scale":
            e = np.zeros_like(legs)
            e[:, self.leg] = size * legs[:, self.leg]
            return e
        if self.kind == "warming":
            n = legs.shape[0]
            t = (
                np.linspace(0.0, 1.0, n)
                if self.over_commands is None
                else np.minimum(np.arange(n) / self.over_commands, 1.0)
            )[:, None]
            return MATERIALS["steel"][0] * size * t * (legs + geometry.length_offsets)
        raise ValueError(f"unknown leg error {self.kind!r}: expected one of {', '.join(LEG_ERROR_KINDS)}")

    def to_dict(self) -> dict[str, Any]:
        """The document form (``leg`` 1-based)."""
        out = {"kind": self.kind, "size": self.size, "lead_mm": self.lead_mm, "leg": self.leg + 1}
        return out if self.over_commands is None else {**out, "over_commands": self.over_commands}


def actuated(errors: tuple[ActuatorError, ...], commands: np.ndarray, geometry: Geometry) -> np.ndarray:
    """(N, 6) mm the legs' lengths for ``commands`` (N, 6) mm sent in order, each error applied in turn."""
    out = np.asarray(commands, dtype=float)
    for error in errors:
        out = error.physical(out, geometry)
    return out


def parse_actuator_errors(value: Any, field: str = "actuator_errors", seed: int = 0) -> tuple[ActuatorError, ...]:
    """A truth file's ``actuator_errors``: ``[{"kind": ..., "size": ..., "lead_mm": ..., "leg": 1-6}, ...]``.

    Raises:
        InputError: naming the entry's field, with the unit and the accepted values.
    """
    if value is None:
        return ()
    if not isinstance(value, list):
        raise InputError(field, 'expected a list of {"kind", "size"} objects')
    out = []
    for k, doc in enumerate(value):
        where = f"{field}[{k}]"
        if not isinstance(doc, dict):
            raise InputError(where, 'expected {"kind": ..., "size": ...}')
        extra = set(doc) - set(ACTUATOR_ERROR_FIELDS)
        if extra:
            raise InputError(where, unknown_fields(extra, ACTUATOR_ERROR_FIELDS))
        kind = doc.get("kind")
        if kind not in LEG_ERROR_KINDS:
            raise InputError(f"{where}.kind", f"expected one of {', '.join(LEG_ERROR_KINDS)}, got {kind!r}")
        size = _number(doc.get("size"), f"{where}.size", SIZE_UNITS[kind])
        lead = _number(doc.get("lead_mm", 5.0), f"{where}.lead_mm", "mm")
        if lead <= 0:
            raise InputError(f"{where}.lead_mm", f"the screw's lead must be positive (mm), got {lead:g}")
        leg = doc.get("leg", 1)
        if isinstance(leg, bool) or not isinstance(leg, int) or not 1 <= leg <= N_LEGS:
            raise InputError(f"{where}.leg", f"expected a leg number 1-{N_LEGS}, got {leg!r}")
        over = doc.get("over_commands", WARMING_COMMANDS)
        if isinstance(over, bool) or not isinstance(over, int) or over < 1:
            raise InputError(f"{where}.over_commands", f"expected a positive number of commands, got {over!r}")
        fields = {"kind": kind, "size": size, "lead_mm": lead, "leg": leg - 1, "seed": seed}
        out.append(ActuatorError(**fields, over_commands=over if kind == "warming" else None))
    return tuple(out)


def _number(value: Any, where: str, unit: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
        raise InputError(where, f"expected a finite number ({unit}), got {value!r}")
    return float(value)
