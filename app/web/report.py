"""Self-contained HTML report of a calibration result (Jinja2 template, figures inline as PNG).

The first screen answers: which actuator and session, when and with what
instrument, usable or not and why, accuracy before and after, which samples to
re-measure, and whether the actuator drifted since the previous calibration.
The figures and the detailed lists follow (the lists collapsed). Units mm, deg.
"""

from __future__ import annotations

import base64
import csv
import io
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from jinja2 import Environment, FileSystemLoader, select_autoescape

from app.web import report_figures as figs
from app.web.report_conditions import conditions_section, leg_terms_section
from factors.result.document import POSE_COMPONENTS, CalibrationResult

TEMPLATES = Path(__file__).resolve().parent / "templates"
_env = Environment(loader=FileSystemLoader(TEMPLATES), autoescape=select_autoescape(["html"]))


MAX_METADATA_ROWS = 12


@dataclass
class ReportContext:
    """What the report says about where the result came from (all optional).

    Attributes:
        actuator: the actuator's name.
        session: the session's name or id.
        date: when the calibration ran (text).
        metadata: the session's metadata (instrument, elevation, temperature, ...).
    """

    actuator: str | None = None
    session: str | None = None
    date: str | None = None
    metadata: dict[str, Any] = field(default_factory=dict)
    session_ids: list[int] | None = None  # the stored ids of sessions calibrated together, in their order


# Session metadata the report names (the rest is folded away under "session metadata")
METADATA_LABELS = {
    "instrument": "instrument",
    "operator": "operator",
    "site": "site",
    "name": "session name",
    "elevation_deg": "elevation (deg)",
    "temperature_c": "temperature (C)",
    "wind_m_s": "wind (m/s)",
    "notes": "notes",
}


def _fmt(value: Any, digits: int = 4) -> str:
    if value is None or (isinstance(value, float) and not np.isfinite(value)):
        return "-"
    if isinstance(value, float):
        return f"{value:.{digits}g}"
    return str(value)


def _data_url(text: str, media_type: str) -> str:
    return f"data:{media_type};base64," + base64.b64encode(text.encode()).decode()


def _csv(header: list[str], rows: list[list[Any]]) -> str:
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(header)
    writer.writerows(rows)
    return out.getvalue()


def _accuracy(result: CalibrationResult, predicted: tuple | None) -> list[tuple[str, str, str]]:
    """Rows of the before / after table: validation when present, else leg misfit and prediction."""
    rows = []
    val = result.validation
    if val is not None and val.model is not None:
        basis = "true machine" if val.basis == "truth" else "held-out measurements"
        if val.in_sample:
            basis = "IN-SAMPLE: the calibration's own samples, not held out"
        nominal = val.nominal
        rows.append(
            (
                f"command position error, mean / max (mm, {basis})",
                f"{_fmt(nominal.position_mean_mm)} / {_fmt(nominal.position_max_mm)}" if nominal else "-",
                f"{_fmt(val.model.position_mean_mm)} / {_fmt(val.model.position_max_mm)}",
            )
        )
        rows.append(
            (
                f"command orientation error, mean / max (deg, {basis})",
                f"{_fmt(nominal.orientation_mean_deg)} / {_fmt(nominal.orientation_max_deg)}" if nominal else "-",
                f"{_fmt(val.model.orientation_mean_deg)} / {_fmt(val.model.orientation_max_deg)}",
            )
        )
    kept = result.weights.min(axis=1) > 0  # samples with every component kept
    after = result.clean_leg_rms_mm()
    before = "-"
    if result.poses is not None and kept.any():
        from kinematics.inverse import leg_lengths

        # the nominal's misfit: the calibrated residual plus the change of the model's legs
        change = leg_lengths(result.model, result.poses) - leg_lengths(result.nominal, result.poses)
        before = _fmt(float(np.sqrt(np.mean((result.leg_residuals_mm + change)[kept] ** 2))))
    rows.append(("leg misfit on the calibration samples, RMS of clean samples (mm)", before, _fmt(after)))
    a = result.accuracy
    if a is not None:
        rows.append(("predicted command error: what you will get, mean (mm / deg)", "-", _pair(a, "predicted")))
        rows.append(("... from the covariance alone (mm / deg)", "-", _pair(a, "covariance")))
        if a.repeatability is not None:  # the machine's share (trusted spec) or what it would be
            r = a.repeatability
            label = (
                "... of which the machine's repeatability"
                if r["trusted"]
                else "... the machine's, were the excess not the instrument's"
            )
            rows.append((f"{label} (mm / deg)", "-", f"{_fmt(r['position_mm'])} / {_fmt(r['orientation_deg'])}"))
        rows.append(
            ("... cross-validated: refits without each fold, on less data (mm / deg)", "-", _pair(a, "cross_validated"))
        )
    elif predicted is not None:  # a result without an accuracy block: the figure's poses and draws
        rows.append(("predicted command position error over the workspace (mm)", "-", _fmt(float(predicted[1].mean()))))
    return rows


def _pair(accuracy, prefix: str) -> str:
    """``position / orientation`` of one of the accuracy block's figures, '-' where absent."""
    pos, ori = (getattr(accuracy, f"{prefix}_{unit}") for unit in ("position_mm", "orientation_deg"))
    return f"{_fmt(pos) if pos is not None else '-'} / {_fmt(ori) if ori is not None else '-'}"


UNSEEN = (
    "a scale error of the tracker (e.g. 5e-5 over a 564 mm distance: 0.028 mm): it scales the measured poses and "
    "the calibrated joints alike",
    "a drift of the tracker that is constant over the campaign: it moves every measured pose alike",
    "an offset of the base frame the model does not have (the tracker's or the base's reference misplaced): the "
    "joints absorb it",
)


def _held_out_warnings(result: CalibrationResult) -> list[str]:
    """The held-out evidence's statement when it speaks against the claim (not supported, or outliers)."""
    evidence = result.validation.evidence if result.validation is not None else None
    if evidence is None or (evidence.supported is not False and not evidence.outlier_samples):
        return []
    return [evidence.statement]


def adequacy_section(result: CalibrationResult) -> dict | None:
    """The report's adequacy block: verdict, reasons, tests, and the sources self-calibration cannot see."""
    a = result.accuracy
    if a is None:
        return None
    verdict = {True: "yes", False: "NO", None: "not checked"}[a.model_adequate]
    reasons = list(a.reasons)
    if _held_out_warnings(result):  # the calibration's own checks passed, the held-out data disagree: say both
        verdict += " on the calibration's own samples; the held-out samples disagree"
        reasons += _held_out_warnings(result)
    tests = [
        (t["name"], t["effect"], f"{t['statistic']:.1f} on {t['dof']}", _p_text(t["p_value"]), t["significant"])
        for t in a.tests
    ]
    declared = [f"{k.replace('_', ' ')}: {v:g}" for k, v in a.unseen.items()]
    selection = None
    if result.term_selection:
        from factors.terms.selection import selection_table

        selection = {"rows": selection_table(result.term_selection), "why": result.term_selection["why"]}
    return {
        "verdict": verdict,
        "reasons": reasons,
        "tests": tests,
        "basis": a.predicted_basis,
        "unseen": UNSEEN,
        "declared": declared,
        "selection": selection,
    }


def _facts(result: CalibrationResult, context: ReportContext) -> list[tuple[str, str]]:
    meta = context.metadata or {}
    rows = [
        ("solver", _converged_sentence(result)),
        ("method", result.options.method),
        ("parameters", f"{result.n_params}, rank {result.identifiability.get('rank', '-')}"),
        ("variance factor", _fmt(result.variance_factor)),
    ]
    if result.noise is not None:
        ratio = ", ".join(f"{g} {r:.2f}x" for g, r in result.noise.ratios().items())
        rows.append(("noise: estimated / declared", ratio if result.noise.learned else "declared (not learned)"))
    for key, label in METADATA_LABELS.items():  # what the session declared, named
        value = meta.get(key)
        if isinstance(value, str | int | float) and not isinstance(value, bool):
            rows.append((label, _fmt(value)))
    if meta.get("simulated"):
        rows.append(("data", f"simulated (seed {meta.get('seed', '-')})"))
    if result.registration is not None:
        reg = result.registration.to_dict()
        rows.append(("base_T_tracker (mm, deg)", " ".join(f"{v:.3f}" for v in reg["base_T_tracker"])))
    ids = context.session_ids
    for s in result.sessions or []:  # sessions calibrated together, by their stored ids when known
        c = s.get("conditions")
        at = f" at {c['elevation_deg']:.1f} deg, {c['temperature_c']:.1f} C" if c else ""
        name = f"session {ids[s['index']]}" if ids and s["index"] < len(ids) else f"session file {s['index'] + 1}"
        rows.append((name, f"{s['n_samples']} samples{at}"))
    return rows


def _converged_sentence(result: CalibrationResult) -> str:
    """One plain sentence on how the solver ended (the stages' details are in the report's folded lists)."""
    if result.converged:
        return "converged: the estimate is at the optimum of the robust fit"
    lm = result.terminations.get("lm")
    return "did NOT converge" + (f": {lm.message}" if lm else "")


def _other_metadata(meta: dict[str, Any]) -> list[tuple[str, str]]:
    """Session metadata the facts do not name (folded at the end of the report)."""
    skip = set(METADATA_LABELS) | {"simulated", "seed"}
    return [
        (str(k), _fmt(v))
        for k, v in list(meta.items())[:MAX_METADATA_ROWS]
        if k not in skip and not isinstance(v, dict | list)
    ]


def _drift(result: CalibrationResult, previous: CalibrationResult | None) -> tuple[str, str, list]:
    if previous is None:
        return "no previous calibration to compare with.", "", []
    from factors.drift.compare import comparable, compare

    reason = comparable(previous, result)
    if reason is not None:  # a model of another shape: say so rather than fail the report
        return f"not comparable ({reason}).", "", []
    d = compare(previous, result).to_dict()
    attribution = d.get("attribution") or {}
    where = ""
    if d["changed"] and attribution.get("explains"):
        change = ", ".join(f"{k} {v:+.4f} mm" for k, v in attribution["change"].items())
        where = f"; explained by leg {attribution['leg']} ({change})"
    moved = d["command_change"]["position_mm"]
    parameters = (
        f"parameters beyond |z| = {d['z_threshold']:.2f}: {', '.join(d['significant']) or 'none'}"
        if d["parameters"]
        else "single parameters not compared (the frame conventions differ)"
    )
    detail = (
        f"Compared on {d['comparison']['basis']}; {d['comparison']['gauge']}. Mahalanobis distance "
        f"{d['mahalanobis']:.2f} over {d['dof']} dof ({_p_text(d['p_value'])}); commanded poses move by "
        f"{_fmt(moved.get('mean'))} mm on average (noise alone: {_fmt(moved.get('noise_mean'))} mm; practical "
        f"threshold {_fmt(d['practical_threshold']['position_mm'])} mm); {parameters}."
    )
    rows = sorted(d["parameters"], key=lambda p: -abs(p["z"]))[:10]
    return f"{d['verdict']}{where}.", detail, rows  # Jinja reads p.name from the dicts


PARAMETERS_NOTE = (
    "Single parameters are weakly known along combinations the commands hardly depend on (with the joints of "
    "each plate in one plane, a leg's length offset dl and its joints' z move its command alike), so their "
    "+-2 sigma bars can reach millimetres while the commands, and the predicted accuracy above, are known to "
    "micrometres: what the actuator does depends only on the well-determined combinations."
)


def _figures(result: CalibrationResult, predicted: tuple | None) -> list[tuple[str, str, str]]:
    """(title, image, note) of each figure, in reading order."""
    names, cov, ident = list(result.names), result.covariance, result.identifiability
    out = [("Residuals per axis against pose index (mm, deg)", figs.figure_residuals(result, "index"), "")]
    if np.all(np.isfinite(result.distances_mm)):
        out.append(("Residuals per axis against distance from home", figs.figure_residuals(result, "distance"), ""))
    if predicted is not None:
        figure = figs.figure_uncertainty(result.model, *predicted)
        out.append(("Predicted command accuracy over the workspace (mm, deg)", figure, ""))
    figure = figs.figure_parameters(names, result.theta, result.std)
    out.append(("Parameter estimates +- 2 sigma", figure, PARAMETERS_NOTE))
    if np.all(np.isfinite(cov)):
        out.append(("Parameter correlation", figs.figure_correlation(names, cov, result.layout.per_leg), ""))
    if ident.get("singular_values"):
        out.append(("Identifiability", figs.figure_singular_values(ident["singular_values"]), ""))
    return out


def _calibrated_at(result: CalibrationResult) -> str | None:
    """``result.calibrated_at`` as "2026-12-18 20:15 UTC", or None when the Result does not say."""
    from datetime import datetime

    try:
        return f"{datetime.strptime(result.calibrated_at, '%Y-%m-%dT%H:%M:%SZ'):%Y-%m-%d %H:%M} UTC"
    except ValueError:
        return None


def render_report(
    result: CalibrationResult, previous: CalibrationResult | None = None, context: ReportContext | None = None
) -> str:
    """HTML text of the report of a result; ``previous`` (an earlier result of the same actuator) adds drift."""
    from factors.solve.identifiability import describe_direction

    context = context or ReportContext()
    date = _calibrated_at(result) or context.date  # the calibration's own time; the context's for older Results
    title = " / ".join(p for p in (context.actuator, context.session, date) if p) or "calibration"
    instrument = context.metadata.get("instrument")
    subtitle = f"measured with {instrument}" if isinstance(instrument, str) and instrument else ""
    drift_verdict, drift_detail, drift_rows = _drift(result, previous)
    predicted = result.predicted_command_errors()
    rejected = result.weights == 0
    remeasure = [int(i) for i in np.flatnonzero(rejected.sum(axis=1) >= 3)]
    gate = result.quality
    parameters = [[name, float(v), float(s)] for name, v, s in zip(result.names, result.theta, result.std, strict=True)]
    residual_rows = [
        [n, *result.leg_residuals_mm[n].tolist(), *result.whitened_residuals[n].tolist(), *result.weights[n].tolist()]
        for n in range(result.weights.shape[0])
    ]
    header = ["sample", *(f"leg{i}_mm" for i in range(1, 7))]
    header += [f"whitened_{a}" for a in POSE_COMPONENTS] + [f"weight_{a}" for a in POSE_COMPONENTS]
    return _env.get_template("report.html").render(
        title=title,
        subtitle=subtitle or "",
        usable=result.usable,
        gate_reasons=list(gate.reasons) if gate else [],
        requirement=result.accuracy.requirement if result.accuracy is not None else None,
        accuracy=_accuracy(result, predicted),
        facts=_facts(result, context),
        n_samples=result.weights.shape[0],
        rejected_components=int(rejected.sum()),
        rejected_percent=100.0 * float(rejected.mean()),
        remeasure=remeasure,
        drift_verdict=drift_verdict,
        drift_detail=drift_detail,
        drift_rows=drift_rows,
        warnings=result.warnings + _held_out_warnings(result),
        parameters_csv=_data_url(_csv(["name", "value", "std"], parameters), "text/csv"),
        residuals_csv=_data_url(_csv(header, residual_rows), "text/csv"),
        figures=_figures(result, predicted),
        whitened_figure=figs.figure_residuals(result, "index", whitened=True),
        stages=[(stage, t.message) for stage, t in result.terminations.items()],
        other_metadata=_other_metadata(context.metadata or {}),
        weak=[describe_direction(d) for d in result.identifiability.get("weak_directions", [])],
        correlations=result.correlation_warnings(),
        parameters=[(n, _fmt(v), _fmt(s)) for n, v, s in parameters],
        version=result.software_version,
        conditions=conditions_section(result),
        leg_terms=leg_terms_section(result),
        adequacy=adequacy_section(result),
    )


def _p_text(p: float) -> str:
    """A p-value as text; below double precision's resolution it is a bound, not 0."""
    return "p < 1e-12" if p < 1e-12 else f"p = {p:.3g}"
