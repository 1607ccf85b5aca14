"""A calibration's key figures and drift, computed once when it completes (lists never parse result bodies).

The summary is a small JSON object stored beside the result (``calibrations.summary``):
converged, usable, variance factor, outlier samples, clean leg RMS (mm), the
validation figure (mm) and whether it is held out, the predicted accuracy (mm,
deg) and whether the model was found adequate (``accuracy`` block), the frame convention, the
condition terms kept, the comparison key (calibrations with equal keys are
comparable: :func:`factors.drift.compare.comparable`), and ``drift``: the verdict
against the previous comparable calibration of another session of the same
actuator (``from_id``, mean command change in mm, ``changed``, ``verdict``), or
a ``note`` saying why there is none.
"""

from __future__ import annotations

import hashlib
import json
import math
from typing import Any

from factors.result.document import CalibrationResult


def comparison_key(result: CalibrationResult) -> str | None:
    """Equal for calibrations :func:`factors.drift.compare.comparable` accepts (same model, reference, nominal); None
    when the result has no finite covariance (comparable with nothing)."""
    import numpy as np

    if not np.all(np.isfinite(result.covariance)):
        return None
    reference = None if result.conditions is None else [round(float(v), 9) for v in result.conditions.reference]
    nominal = result.nominal.to_dict()
    text = json.dumps([list(result.names), reference, nominal], sort_keys=True, default=float)
    return hashlib.sha256(text.encode()).hexdigest()[:32]


def session_summary(document: dict[str, Any]) -> dict[str, Any]:
    """What a list shows of a stored Session document: frame, conditions range, instrument, name."""
    meta = document.get("metadata") or {}
    conditions = [s["conditions"] for s in document.get("samples", []) if "conditions" in s]
    if document.get("conditions"):
        conditions.append(document["conditions"])
    ranges = None
    if conditions:
        ranges = {
            key: [min(c[key] for c in conditions), max(c[key] for c in conditions)]
            for key in ("elevation_deg", "temperature_c")
        }
    text = {k: str(meta[k])[:200] for k in ("instrument", "name", "operator") if isinstance(meta.get(k), str | int)}
    return {
        "frame": document.get("frame", "base"),
        "conditions": ranges,
        "simulated": bool(meta.get("simulated")),
        **text,
    }


def _finite(value: float | None) -> float | None:
    return None if value is None or not math.isfinite(value) else float(value)


def result_summary(result: CalibrationResult, drift: dict[str, Any] | None = None) -> dict[str, Any]:
    """The key figures of a result (module docstring); ``drift`` is kept as given."""
    from factors.drift.compare import frame_convention

    validation, accuracy = result.validation, result.accuracy
    figure = validation.model.position_mean_mm if validation is not None and validation.model is not None else None
    return {
        "converged": bool(result.converged),
        "usable": bool(result.usable),
        "variance_factor": _finite(result.variance_factor),
        "outlier_samples": int(result.outliers.sum()),
        "clean_leg_rms_mm": _finite(result.clean_leg_rms_mm()),
        "validation_position_mm": _finite(figure),
        "in_sample": bool(validation is not None and validation.in_sample),
        "frame": frame_convention(result),
        "terms": None if result.conditions is None else list(result.conditions.terms),
        "predicted_position_mm": None if accuracy is None else _finite(accuracy.predicted_position_mm),
        "predicted_orientation_deg": None if accuracy is None else _finite(accuracy.predicted_orientation_deg),
        "model_adequate": None if accuracy is None else accuracy.model_adequate,
        "required_position_mm": None
        if accuracy is None or not accuracy.requirement
        else accuracy.requirement["required_position_mm"],
        "meets_requirement": None if accuracy is None or not accuracy.requirement else accuracy.requirement["meets"],
        "comparison_key": comparison_key(result),
        "drift": drift,
    }


def drift_entry(previous_id: int, previous: CalibrationResult, result: CalibrationResult) -> dict[str, Any]:
    """The summary's ``drift`` against an earlier comparable calibration."""
    from factors.drift.compare import compare

    d = compare(previous, result)
    return {
        "from_id": previous_id,
        "position_mm": d.command_change["position_mm"]["mean"],
        "changed": d.changed,
        "cannot_tell": d.cannot_tell,
        "verdict": d.verdict,
    }


def summary_with_drift(db, job, summary: dict[str, Any], load_result) -> dict[str, Any]:
    """``summary`` of ``job``'s (new) result, with its drift against the previous comparable calibration of
    another session of its actuator. ``load_result()`` gives the new typed result; it is called, and the earlier
    result's body loaded, only when there is such a calibration (the comparison keys are in the summaries)."""
    from app.db import crud

    key = summary["comparison_key"]
    earlier = crud.earlier_summaries(db, job)
    if not earlier:
        return summary
    for other in earlier:
        if key is not None and (other.summary or {}).get("comparison_key") == key:
            previous = CalibrationResult.from_dict(crud.load_result(db, other.id), "previous")
            return {**summary, "drift": drift_entry(other.id, previous, load_result())}
    return {**summary, "drift": {"note": "no earlier comparable calibration of another session"}}


def ensure_summaries(db, jobs: list) -> None:
    """Fill the summary of calibrations stored before summaries existed (once: parsed and stored, no drift)."""
    from sqlalchemy import update

    from app.db import crud
    from app.db.models import CalibrationJob
    from kinematics.errors import InputError

    for job in jobs:
        if job.summary is None and job.status in ("succeeded", "failed"):
            body = crud.load_result(db, job.id)
            if body is None:
                continue
            try:
                summary = result_summary(CalibrationResult.from_dict(body, "result"))
            except InputError as exc:  # a document this version cannot read: the row says so
                summary = {"unreadable": str(exc)}
            db.execute(update(CalibrationJob).where(CalibrationJob.id == job.id).values(summary=summary))
            job.summary = summary
    db.commit()


def ensure_session_summaries(db, sessions: list) -> None:
    """Fill the summary of sessions stored before summaries existed (once: their document read and stored)."""
    from sqlalchemy import select, update

    from app.db.models import MeasurementSession

    for stored in sessions:
        if stored.summary is None:
            document = db.scalar(select(MeasurementSession.document).where(MeasurementSession.id == stored.id))
            summary = session_summary(document or {})
            db.execute(update(MeasurementSession).where(MeasurementSession.id == stored.id).values(summary=summary))
            stored.summary = summary
    db.commit()
