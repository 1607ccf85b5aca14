"""Actuator errors in leg space, applied to a simulated session: machines the model does not describe.

A real hexapod's legs are not the ideal length a command gives: a lead screw has
play (backlash) and a periodic pitch error, an encoder a scale error and a
nonlinearity over the stroke, and legs warm up during a session. Here a session
simulated from the true legs ``l`` (N, 6) mm, commanded in sample order, reports
the legs the control software commanded, ``l - e(l)``: the machine at command
``c`` has the physical length ``c + e``. Each kind's ``e`` (mm):

* ``backlash``: ``size`` times the sign of each leg's commanded change since the previous
  sample (0 for the first sample and unchanged legs);
* ``pitch``: ``size sin(2 pi l / lead_mm + phase_i)``, a random phase per leg;
* ``stroke``: ``size u^2``, ``u`` the leg's length over its commanded range mapped to -1..1;
* ``scale``: ``size`` (relative, e.g. 4e-4 for 400 ppm) times ``l`` on one leg (``leg``, 0-based);
* ``warming``: the legs' steel (nominal ``alpha`` 1/K) warming by ``size`` K from the first sample
  to the last, ``alpha size t L_i`` with ``t`` 0..1 and ``L_i = l_i + length_offsets_i``.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from kinematics.geometry import Geometry
from kinematics.materials import MATERIALS
from kinematics.session import Session

LEG_ERROR_KINDS = ("backlash", "pitch", "stroke", "scale", "warming")


def leg_error(
    legs: np.ndarray, kind: str, size: float, geometry: Geometry, lead_mm: float = 5.0, leg: int = 0, seed: int = 0
) -> np.ndarray:
    """(N, 6) the error ``e`` (mm) of true legs ``legs`` (N, 6) mm commanded in order (module docstring)."""
    legs = np.asarray(legs, dtype=float)
    if kind == "backlash":
        signs = np.zeros_like(legs)
        signs[1:] = np.sign(np.diff(legs, axis=0))
        return size * signs
    if kind == "pitch":
        phase = np.random.default_rng(seed).uniform(0, 2 * np.pi, legs.shape[1])
        return size * np.sin(2 * np.pi * legs / lead_mm + phase)
    if kind == "stroke":
        low, high = legs.min(axis=0), legs.max(axis=0)
        u = (legs - 0.5 * (low + high)) / np.maximum(0.5 * (high - low), 1e-9)
        return size * u**2
    if kind == "scale":
        e = np.zeros_like(legs)
        e[:, leg] = size * legs[:, leg]
        return e
    if kind == "warming":
        t = np.linspace(0.0, 1.0, legs.shape[0])[:, None]
        return MATERIALS["steel"][0] * size * t * (legs + geometry.length_offsets)
    raise ValueError(f"unknown leg error {kind!r}: expected one of {', '.join(LEG_ERROR_KINDS)}")


def with_leg_error(session: Session, kind: str, size: float, **kwargs) -> Session:
    """``session`` reporting the commands of a machine with the actuator error ``kind`` (module docstring)."""
    e = leg_error(session.leg_lengths, kind, size, session.geometry, **kwargs)
    return replace(session, leg_lengths=session.leg_lengths - e)
