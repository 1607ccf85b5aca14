"""Several sessions of one actuator as one calibration input.

Sessions measured on different days, at different elevations and temperatures,
share the actuator's parameters; each keeps its own conditions and (tracker
frame) its own ``base_T_tracker``. :func:`combine_sessions` stacks them into one
:class:`kinematics.session.Session` whose ``session_index`` says where each
sample came from.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from kinematics.errors import InputError
from kinematics.geometry import same_geometry
from kinematics.session import Session


def combine_sessions(sessions: Sequence[Session], field_name: str = "sessions") -> Session:
    """One Session of the samples of ``sessions`` (in order), with ``session_index`` set.

    A single session is returned unchanged. The first session's noise is the declared one
    (the calibration learns the noise from the data by default).

    Raises:
        InputError: no sessions, different nominal geometries or frames, or conditions given for
            some sessions only (naming ``sessions[k]``).
    """
    if not sessions:
        raise InputError(field_name, "expected one or more sessions")
    if len(sessions) == 1:
        return sessions[0]
    first = sessions[0]
    with_conditions = [s.conditions is not None for s in sessions]
    for k, s in enumerate(sessions[1:], start=1):
        if s.frame != first.frame:
            raise InputError(
                f"{field_name}[{k}].frame",
                f"is {s.frame!r} but {field_name}[0] is {first.frame!r}: calibrate sessions of one frame together",
            )
        if not same_geometry(s.geometry, first.geometry):
            raise InputError(
                f"{field_name}[{k}].geometry", f"differs from {field_name}[0]'s: sessions of one actuator share it"
            )
    _refuse_repeated_samples(sessions, field_name)
    if any(with_conditions) and not all(with_conditions):
        k = with_conditions.index(False)
        raise InputError(
            f"{field_name}[{k}].conditions",
            "missing: give every session its conditions ({elevation_deg, temperature_c}) or none of them",
        )
    index = np.concatenate([np.full(s.n_samples, k) for k, s in enumerate(sessions)])
    conditions = np.concatenate([s.conditions for s in sessions]) if all(with_conditions) else None
    metadata = {**first.metadata, "sessions": [s.metadata for s in sessions]}
    return Session(
        first.geometry,
        first.noise,
        np.concatenate([s.leg_lengths for s in sessions]),
        np.concatenate([s.poses for s in sessions]),
        metadata,
        first.frame,
        conditions,
        index,
        max(s.tracker_scale_ppm for s in sessions),  # one instrument's declared errors: the largest holds
        max(s.tracker_drift_mm for s in sessions),
    )


def _refuse_repeated_samples(sessions: Sequence[Session], field_name: str) -> None:
    """Refuse a sample that repeats one of an earlier session to the bit (legs and pose): the same measurement
    counted twice halves the claimed variance. Raises InputError naming both samples."""
    seen: dict[bytes, tuple[int, int]] = {}
    for k, s in enumerate(sessions):
        rows = np.ascontiguousarray(np.c_[s.leg_lengths, s.poses])
        mine: dict[bytes, int] = {}
        for i, row in enumerate(rows):
            key = row.tobytes()
            if key in seen:
                j, m = seen[key]
                repeated = sum(1 for r in rows if r.tobytes() in seen)
                raise InputError(
                    f"{field_name}[{k}].samples[{i}]",
                    f"repeats {field_name}[{j}].samples[{m}] ({repeated} of its {s.n_samples} samples are in "
                    f"{field_name}[{j}]): the same measurements counted twice would claim an accuracy the data do "
                    "not give; calibrate each session once",
                )
            mine.setdefault(key, i)
        seen.update({key: (k, i) for key, i in mine.items()})


def session_slices(session: Session) -> list[np.ndarray]:
    """Sample indices (N_k,) of each combined session, in order (one array for a single session)."""
    if session.session_index is None:
        return [np.arange(session.n_samples)]
    return [np.flatnonzero(session.session_index == k) for k in range(session.n_sessions)]
