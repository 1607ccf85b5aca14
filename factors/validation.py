"""Accuracy of a calibrated model on held-out samples.

Two figures: (1) ``measured``: FK of the measured legs with the model against
the measured pose (includes the measurement noise; needs no truth); (2) with a
truth, the paper's metric (docs/formats.md, accuracy protocol): the model
commands the legs for the target poses, the true machine's FK gives the
reached pose. Tracker-frame held-out sessions are mapped into the base frame
with a registration first.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from factors.result import ErrorSummary, MeasuredErrors, Registration, Validation
from kinematics.errors import InputError
from kinematics.forward import forward_kinematics
from kinematics.geometry import Geometry
from kinematics.metrics import commanded_pose_errors, pose_errors
from kinematics.session import Session
from kinematics.transforms import matrix_pose, pose_matrix


def measured_errors(model: Geometry, session: Session) -> MeasuredErrors:
    """|FK(model, measured legs) - measured pose| over a base-frame session."""
    fk = forward_kinematics(model, session.leg_lengths, initial=session.poses)
    pos, ang = pose_errors(fk.poses, session.poses)
    summary = ErrorSummary.of(pos[fk.converged], ang[fk.converged]) if fk.converged.any() else None
    return MeasuredErrors(summary, tuple(int(i) for i in np.flatnonzero(~fk.converged)))


def to_base_frame(session: Session, registration: Registration | None) -> Session:
    """A tracker-frame session mapped into the base frame with a registration (``X M Y^-1``)."""
    if session.frame == "base":
        return session
    if registration is None:
        raise InputError("frame", "a tracker-frame validation session needs a result with a registration")
    poses = matrix_pose(registration.base_T_platform(pose_matrix(session.poses)))
    return replace(session, poses=poses, frame="base")


def validate_model(
    model: Geometry,
    nominal: Geometry,
    validation: Session,
    truth: Geometry | None = None,
    registration: Registration | None = None,
) -> Validation:
    """The validation block of a result: the model's figures, the nominal's beside them.

    Args:
        model: the calibrated model.
        nominal: the model before calibration.
        validation: held-out samples (base frame, or tracker frame with ``registration``).
        truth: the true machine, when known (simulation): adds the paper's metric.
        registration: maps a tracker-frame session into the base frame.
    """
    validation = to_base_frame(validation, registration)
    measured_model, measured_nominal = measured_errors(model, validation), measured_errors(nominal, validation)
    if truth is not None:
        model_fig = ErrorSummary.of(*commanded_pose_errors(model, truth, validation.poses))
        nominal_fig = ErrorSummary.of(*commanded_pose_errors(nominal, truth, validation.poses))
        return Validation("truth", model_fig, nominal_fig, measured_model, measured_nominal)
    return Validation("measured", measured_model.summary, measured_nominal.summary, measured_model, measured_nominal)
