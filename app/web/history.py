"""An actuator's calibration history: accuracy and drift per campaign, and its trend plot (inline SVG)."""

from __future__ import annotations

from dataclasses import dataclass

from app.db.models import CalibrationJob


@dataclass(frozen=True)
class HistoryPoint:
    """One calibration on the actuator's timeline.

    Attributes:
        job_id: the calibration.
        accuracy_mm: held-out validation mean position error (mm) when validated, else the fit's RMS
            leg misfit over clean samples (mm); None without a result.
        validated: whether ``accuracy_mm`` is a held-out validation.
        drift_mm: predicted mean command position change over the workspace against the previous
            succeeded calibration of another session (mm), None when there is none or it is not comparable.
        drift_changed: the drift verdict (a significant command change above the practical threshold).
        drift_note: why there is no drift figure, or empty.
        predicted_mm: the accuracy block's predicted mean command position error (mm), or None.
        adequate: the accuracy block's ``model_adequate`` (None: not checked, or no block).
    """

    job_id: int
    accuracy_mm: float | None
    validated: bool
    drift_mm: float | None = None
    drift_changed: bool | None = None
    drift_note: str = ""
    predicted_mm: float | None = None
    adequate: bool | None = None


def history(jobs: list[CalibrationJob]) -> dict[int, HistoryPoint]:
    """Accuracy and drift of each calibration in ``jobs``, keyed by job id, from their stored summaries
    (:mod:`app.services.summary`; :func:`app.services.summary.ensure_summaries` fills those of older rows):
    no result is parsed."""
    points: dict[int, HistoryPoint] = {}
    for job in jobs:
        s = job.summary or {}
        if "unreadable" in s:  # a stored document this version cannot read: the row says so
            points[job.id] = HistoryPoint(job.id, None, False, drift_note=f"result unreadable: {s['unreadable']}")
            continue
        validated = s.get("validation_position_mm") is not None and not s.get("in_sample")
        accuracy = s.get("validation_position_mm") if validated else s.get("clean_leg_rms_mm")
        drift = s.get("drift") or {}
        points[job.id] = HistoryPoint(
            job.id,
            accuracy,
            validated,
            drift.get("position_mm"),
            drift.get("changed"),
            drift.get("note", "")
            or ("cannot tell (a model does not describe its data)" if drift.get("cannot_tell") else ""),
            s.get("predicted_position_mm"),
            s.get("model_adequate"),
        )
    return points


def drift_text(point: HistoryPoint | None) -> str:
    """The history table's drift cell."""
    if point is None or (point.drift_mm is None and not point.drift_note):
        return "-"
    if point.drift_note:
        return point.drift_note
    return f"{'changed' if point.drift_changed else 'no change'}, command moves {point.drift_mm:.4g} mm"
