"""Browser access: a login page (token -> HttpOnly, SameSite=Strict cookie) and a read-only index."""

from __future__ import annotations

import html

from fastapi import APIRouter, Form, Request
from fastapi.responses import HTMLResponse, RedirectResponse, Response

from app.api.deps import SessionDep, TokenDep
from app.core.security import (
    SESSION_COOKIE,
    SESSION_SECONDS,
    make_session_cookie,
    request_session_cookie,
    revoke_session_cookie,
    session_cookie_valid,
    token_matches,
)
from app.db import crud
from app.db.collimations import list_collimations
from app.db.models import CalibrationJob, MeasurementSession
from app.services.summary import ensure_summaries
from app.web.campaigns import campaigns_section
from app.web.collimations import collimations_section
from app.web.history import drift_text, history
from app.web.plots import trend_svg

router = APIRouter(include_in_schema=False)

STYLE = """<style>
body { font-family: system-ui, sans-serif; margin: 2em; max-width: 1000px; color: #222; }
table { border-collapse: collapse; } th, td { border: 1px solid #ccc; padding: 4px 10px; text-align: left; }
.scroll { overflow-x: auto; } .muted { color: #666; }
@media (max-width: 700px) { body { margin: 0.6em; } th, td { padding: 3px 5px; font-size: 13px; } }
.succeeded { color: #176117; } .failed { color: #a33; } .queued, .running { color: #a67c00; }
.cancelled { color: #666; }
/* the charts come twice, wide and narrow: each screen shows the one whose text is readable at its width */
.narrow { display: none; } @media (max-width: 700px) { .wide { display: none; } .narrow { display: block; } }
</style>"""


LOGOUT = '<form method="post" action="/logout" style="float:right"><button id="logout">Sign out</button></form>'


def _page(title: str, body: str, status_code: int = 200, logout: bool = True) -> HTMLResponse:
    return HTMLResponse(
        f'<!DOCTYPE html><html lang="en"><head><meta charset="utf-8">'
        '<meta name="viewport" content="width=device-width, initial-scale=1">'
        f"<title>{html.escape(title)}</title>{STYLE}"
        f"</head><body>{LOGOUT if logout else ''}<h1>{html.escape(title)}</h1>{body}</body></html>",
        status_code=status_code,
    )


def _logged_in(request: Request, token: str) -> bool:
    return session_cookie_valid(request_session_cookie(request), token)


def _number(value, digits: int = 3) -> str:
    return "-" if value is None else f"{value:.{digits}g}"


@router.get("/login")
def login_page(error: str | None = None) -> HTMLResponse:
    """The login form."""
    note = '<p class="failed">Wrong token.</p>' if error else ""
    return _page(
        "subcal: sign in",
        f"""{note}<form method="post" action="/login">
<label>API token <input type="password" name="token" id="token" autocomplete="current-password" required></label>
<button type="submit" id="submit">Sign in</button></form>
<p class="muted" id="where">The token is the service's <code>SUBCAL_API_TOKEN</code>; when that is unset, the service
generated it into <code>data/api_token</code> in its data directory (<code>SUBCAL_DATA_DIR</code>), readable by the
account that runs it: <code>cat data/api_token</code> on the server.</p>""",
        logout=False,
    )


@router.post("/login")
def login(request: Request, real: TokenDep, token: str = Form(...)) -> Response:
    """Exchange the API token for a session cookie (HttpOnly, SameSite=Strict)."""
    if not token_matches(token, real):
        return RedirectResponse("/login?error=1", status_code=303)
    response = RedirectResponse("/ui", status_code=303)
    response.set_cookie(
        SESSION_COOKIE,
        make_session_cookie(real),
        max_age=SESSION_SECONDS,
        httponly=True,
        samesite="strict",
        secure=request.url.scheme == "https",
    )
    return response


@router.post("/logout")
def logout(request: Request, token: TokenDep) -> Response:
    """End the browser session (a cookie this server signed is revoked on the server, not only deleted in the
    browser; anything else is not remembered)."""
    revoke_session_cookie(request_session_cookie(request), token)
    response = RedirectResponse("/login", status_code=303)
    response.delete_cookie(SESSION_COOKIE)
    return response


@router.get("/favicon.ico")
def favicon() -> Response:
    """The browsers' tab icon (Swagger UI's, served from the installed package)."""
    import importlib.resources

    icon = importlib.resources.files("fastapi_offline") / "static" / "favicon.png"
    return Response(icon.read_bytes(), media_type="image/png", headers={"Cache-Control": "max-age=86400"})


@router.get("/")
def root() -> Response:
    """The browser's start page."""
    return RedirectResponse("/ui", status_code=307)


def _status(job: CalibrationJob) -> str:
    return f'<span class="{job.status}">{job.status}</span>'


@router.get("/ui")
def index(request: Request, db: SessionDep, token: TokenDep) -> Response:
    """Actuators with their latest calibration."""
    if not _logged_in(request, token):
        return RedirectResponse("/login", status_code=303)
    overview = crud.actuator_overview(db)
    ensure_summaries(db, [latest for _, _, latest in overview if latest is not None])
    rows = [_index_row(a, n_sessions, latest) for a, n_sessions, latest in overview]
    table = (
        '<div class="scroll"><table id="actuators"><tr><th>actuator</th><th>sessions</th><th>latest calibration</th>'
        "<th>finished (UTC)</th><th>predicted mm</th><th>requirement</th><th>drift</th></tr>"
        + "".join(rows)
        + "</table></div>"
    )
    return _page("subcal: actuators", table if rows else "<p>No actuators yet.</p>")


def _index_row(actuator, n_sessions: int, latest: CalibrationJob | None) -> str:
    """An actuator's row of the index: its latest calibration's date, claim, requirement verdict and drift."""
    name = f'<td><a href="/ui/actuators/{actuator.id}">{html.escape(actuator.name)}</a></td><td>{n_sessions}</td>'
    if latest is None:
        return f"<tr>{name}<td>-</td><td></td><td></td><td></td><td></td></tr>"
    s = latest.summary or {}
    finished = f"{latest.finished_at:%Y-%m-%d %H:%M}" if latest.finished_at else "-"
    predicted = _number(s.get("predicted_position_mm"), 4)
    required = s.get("required_position_mm")
    verdict = "-"
    if required is not None:
        said = {True: "meets", False: "DOES NOT MEET", None: "cannot tell"}[s.get("meets_requirement")]
        verdict = f"{said} {required:g} mm"
    drift = drift_text(history([latest]).get(latest.id))
    return (
        f"<tr>{name}<td>{latest.id}: {_status(latest)}</td><td>{finished}</td><td>{html.escape(predicted)}</td>"
        f"<td>{html.escape(verdict)}</td><td>{html.escape(drift)}</td></tr>"
    )


def _figures(job: CalibrationJob) -> str:
    s = job.summary or {}
    if not s or "unreadable" in s:
        return ""
    figures = (
        f"converged {s.get('converged')}, variance factor {_number(s.get('variance_factor'))}, "
        f"outlier samples {s.get('outlier_samples')}"
    )
    if s.get("predicted_position_mm") is not None:
        adequate = {True: "", False: " (model misses an effect)", None: " (adequacy not checked)"}
        figures += f", predicted {s['predicted_position_mm']:.4f} mm{adequate[s.get('model_adequate')]}"
    if s.get("required_position_mm") is not None:  # usable and meeting the requirement are two answers
        verdict = {True: "meets", False: "DOES NOT MEET", None: "cannot tell against"}[s.get("meets_requirement")]
        figures += f", {verdict} the required {s['required_position_mm']:g} mm"
    if s.get("validation_position_mm") is not None:
        kind = "in-sample check" if s.get("in_sample") else "validation"
        figures += f", {kind} {s['validation_position_mm']:.4f} mm"
    if s.get("terms") is not None:  # condition terms: which the tests kept
        figures += f", condition terms {'+'.join(s['terms']) or 'none supported'}"
    return figures


PAGE_ROWS = 25  # rows per page of the calibration and session tables
TREND_ROWS = 500  # calibrations drawn in the trend plots (the newest)


@router.get("/ui/actuators/{actuator_id}")
def actuator_page(actuator_id: int, request: Request, db: SessionDep, token: TokenDep, page: int = 1) -> Response:
    """One actuator: trend plots over time, its calibrations (key figures, drift, reports) and its sessions
    (frame, conditions, samples, instrument, name), a page of each at a time."""
    if not _logged_in(request, token):
        return RedirectResponse("/login", status_code=303)
    actuator = crud.get_actuator(db, actuator_id) if 1 <= actuator_id < 2**63 else None
    if actuator is None:
        return _page("Not found", f"<p>No actuator {actuator_id}.</p>", status_code=404)
    page = max(1, min(page, 10**6))
    offset = (page - 1) * PAGE_ROWS
    trend_jobs = crud.list_calibrations(db, actuator_id, limit=TREND_ROWS)
    ensure_summaries(db, trend_jobs)
    points = history(trend_jobs)
    dated = [job for job in reversed(trend_jobs) if job.id in points]
    trend = trend_svg(
        [points[j.id] for j in dated], [j.finished_at or j.created_at for j in dated], actuator.required_accuracy_mm
    )
    jobs = crud.list_calibrations(db, actuator_id, limit=PAGE_ROWS, offset=offset)
    ensure_summaries(db, jobs)
    points.update(history(jobs))
    n_jobs, n_sessions = (
        crud.count_rows(db, CalibrationJob, actuator_id),
        crud.count_rows(db, MeasurementSession, actuator_id),
    )
    required = f", required accuracy {actuator.required_accuracy_mm:g} mm" if actuator.required_accuracy_mm else ""
    body = (
        f'<p><a href="/ui">all actuators</a>{html.escape(required)}</p><h2>Calibration history</h2>'
        + (trend or '<p class="muted">The trend plots appear with two calibrations.</p>')
        + _calibrations_table(jobs, points)
        + campaigns_section(crud.list_campaigns(db, actuator_id, limit=PAGE_ROWS))
        + collimations_section(list_collimations(db, actuator_id, limit=PAGE_ROWS))
        + "<h2>Sessions</h2>"
        + _sessions_table(db, crud.list_sessions(db, actuator_id, limit=PAGE_ROWS, offset=offset))
        + _pager(actuator_id, page, max(n_jobs, n_sessions))
    )
    return _page(f"subcal: {actuator.name}", body)


def _calibrations_table(jobs, points) -> str:
    rows = []
    for job in jobs:
        link = f'<a href="/v1/calibrations/{job.id}/report">report</a>' if job.summary else ""
        error = html.escape((job.error or {}).get("detail", "")) if job.status == "failed" else ""
        finished = f"{job.finished_at:%Y-%m-%d %H:%M}" if job.finished_at else "-"
        rows.append(
            f"<tr><td>{job.id}</td><td>{_sessions_cell(job)}</td><td>{_status(job)}</td><td>{finished}</td>"
            f"<td>{html.escape(_figures(job)) or error}</td><td>{html.escape(drift_text(points.get(job.id)))}</td>"
            f"<td>{link}</td></tr>"
        )
    return (
        '<div class="scroll"><table id="calibrations"><tr><th>id</th><th>session</th><th>status</th>'
        "<th>finished (UTC)</th><th>key figures</th><th>drift since the previous comparable calibration</th><th></th>"
        "</tr>" + "".join(rows) + "</table></div>"
    )


def _sessions_table(db, sessions) -> str:
    from app.services.summary import ensure_session_summaries

    ensure_session_summaries(db, sessions)
    rows = []
    for s in sessions:
        info = s.summary or {}
        c = info.get("conditions")
        where = "-"
        if c:
            el, t = c["elevation_deg"], c["temperature_c"]
            where = f"{_range(el)} deg, {_range(t)} C"
        name = info.get("name") or ("simulated" if info.get("simulated") else "-")
        rows.append(
            f"<tr><td>{s.id}</td><td>{html.escape(str(name))}</td><td>{html.escape(info.get('frame', '-'))}</td>"
            f"<td>{html.escape(where)}</td><td>{s.n_samples}</td>"
            f"<td>{html.escape(str(info.get('instrument', '-')))}</td>"
            f"<td>{s.created_at:%Y-%m-%d %H:%M}</td></tr>"
        )
    return (
        '<div class="scroll"><table id="sessions"><tr><th>id</th><th>name</th><th>frame</th><th>conditions</th>'
        "<th>samples</th><th>instrument</th><th>uploaded (UTC)</th></tr>" + "".join(rows) + "</table></div>"
    )


def _range(values: list[float]) -> str:
    low, high = values
    return f"{low:g}" if low == high else f"{low:g}-{high:g}"


def _pager(actuator_id: int, page: int, rows: int) -> str:
    pages = max(1, -(-rows // PAGE_ROWS))
    if pages == 1:
        return ""
    newer = f'<a href="/ui/actuators/{actuator_id}?page={page - 1}">newer</a>' if page > 1 else "newer"
    older = f'<a href="/ui/actuators/{actuator_id}?page={page + 1}">older</a>' if page < pages else "older"
    return f'<p id="pager">{newer} | page {page} of {pages} | {older}</p>'


def _sessions_cell(job) -> str:
    """The session (or the sessions calibrated together) of a calibration row."""
    return ", ".join(map(str, job.session_ids)) if job.session_ids else str(job.session_id)
