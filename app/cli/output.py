"""What the ``subcal`` command prints for a person: short summaries beside the JSON documents it writes."""

from __future__ import annotations

from factors.result.validation import ErrorSummary, Validation


def _figures(s: ErrorSummary | None, attribute: str) -> str:
    if s is None:
        return "-"
    mean, worst = (
        getattr(s, f"{attribute}_mean_{'mm' if attribute == 'position' else 'deg'}"),
        getattr(s, f"{attribute}_max_{'mm' if attribute == 'position' else 'deg'}"),
    )
    return f"mean {mean:.4g}, max {worst:.4g}"


def validation_summary(v: Validation) -> str:
    """A few lines: before (nominal) and after (calibrated), mean and max, position (mm) and orientation (deg)."""
    basis = {
        "truth": "commanded poses as the true machine reaches them",
        "measured": "the model's forward kinematics of the measured legs against the measured poses",
    }[v.basis]
    n = v.model.n_poses if v.model is not None else 0
    kind = "IN-SAMPLE check (the calibration's own samples)" if v.in_sample else "held-out accuracy"
    lines = [f"{kind} on {n} poses ({basis}):"]
    for label, attribute in (("position (mm)", "position"), ("orientation (deg)", "orientation")):
        lines.append(f"  {label:<18} before {_figures(v.nominal, attribute):<28} after {_figures(v.model, attribute)}")
    if v.evidence is not None:
        lines.append(f"  {v.evidence.statement}")
    unreachable = v.measured_model.unreachable_samples
    if unreachable:
        lines.append(f"  {len(unreachable)} samples the model reaches no pose for: {list(unreachable)[:10]}")
    return "\n".join(lines)


def now_text() -> str:
    """The report's date line: now, UTC."""
    from datetime import UTC, datetime

    return f"{datetime.now(UTC):%Y-%m-%d %H:%M} UTC"


def written(path: str | None) -> str:
    """`` -> PATH`` when a file was written (nothing for stdout)."""
    return f" -> {path}" if path not in (None, "-") else ""


def accuracy_line(accuracy) -> str:
    """One line of what the calibration will give (:class:`factors.accuracy.block.Accuracy`), mm and deg."""
    adequate = {
        True: "the model describes the data",
        False: "the model MISSES an effect (see warnings)",
        None: ("the model's adequacy could not be checked"),
    }[accuracy.model_adequate]
    requirement = f"; {accuracy.requirement['statement']}" if accuracy.requirement else ""
    if accuracy.predicted_position_mm is None:
        return f"predicted command accuracy unavailable; {adequate}{requirement}"
    return (
        f"predicted command accuracy: {accuracy.predicted_position_mm:.4f} mm, "
        f"{accuracy.predicted_orientation_deg:.5f} deg mean ({accuracy.predicted_basis}); {adequate}{requirement}"
    )
