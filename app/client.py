"""A Python client of the subcal REST API for control software (httpx).

    from app.client import Subcal

    with Subcal("http://subcal:8000", token) as api:
        actuator = api.create_actuator("QTT subreflector", "paper")["id"]
        session = api.upload_session(actuator, session_document)["id"]
        job = api.calibrate(session, wait=True, timeout=120)
        legs = api.inverse_kinematics(job["id"], [[0, 0, 564.124, 0, 0, 0]])["leg_lengths"]

Units are mm and deg. Every call sends the bearer token; a 503 (queue full) is
retried after its ``Retry-After`` (with exponential backoff, ``retries`` times);
any other error is raised as :class:`SubcalError` carrying the problem
document's status, title, detail and field.
"""

from __future__ import annotations

import time
from typing import Any

import httpx

from app.client_collimations import CollimationCalls


class SubcalError(Exception):
    """An error answer of the API (an RFC 9457 problem document)."""

    def __init__(self, status: int, title: str, detail: str, field: str | None = None):
        self.status, self.title, self.detail, self.field = status, title, detail, field
        super().__init__(f"{status} {title}: {detail}")


class CalibrationTimeout(SubcalError):
    """The calibration did not end within the time the caller waited."""


# Every REST operation (its OpenAPI operation id) and the client method that calls it (tested against the spec).
OPERATIONS = {
    "health-health": "health",
    "health-metrics": "metrics",
    "presets-list_presets": "presets",
    "actuators-create_actuator": "create_actuator",
    "actuators-list_actuators": "actuators",
    "actuators-read_actuator": "actuator",
    "actuators-update_actuator": "update_actuator",
    "actuators-list_changes": "changes",
    "sessions-remove_session": "remove_session",
    "calibrations-cancel_calibration": "cancel_calibration",
    "actuators-list_sessions": "sessions",
    "sessions-upload_session": "upload_session",  # and upload_csv
    "actuators-drift": "drift",
    "actuators-design": "design",
    "actuators-calibration_history": "history",
    "calibrations-start_multi_session_calibration": "calibrate_sessions",
    "sessions-read_session": "session",
    "calibrations-start_calibration": "calibrate",
    "calibrations-read_calibration": "calibration",
    "calibrations-calibration_report": "report",
    "calibrations-inverse_kinematics": "inverse_kinematics",
    "calibrations-forward_kinematics": "forward_kinematics",
    "calibrations-model": "model",
    "calibrations-validate": "validate",
    "calibrations-reregister": "register",
    "campaigns-start_campaign": "start_campaign",
    "campaigns-list_campaigns": "campaigns",
    "campaigns-read_campaign": "campaign",
    "campaigns-post_measurements": "add_measurements",
    "campaigns-finish_campaign": "finish_campaign",
    "collimations-upload_collimation": "fit_collimation",
    "collimations-read_collimation": "collimation",
    "collimations-list_collimations": "collimations",
    "collimations-collimation_report": "collimation_report",
    "collimations-command_table": "command_table",
}


class Subcal(CollimationCalls):
    """The API's calls as methods (see the module docstring)."""

    def __init__(
        self,
        base_url: str,
        token: str,
        timeout_s: float = 60.0,
        retries: int = 5,
        backoff_s: float = 0.5,
        transport: httpx.BaseTransport | None = None,
    ):
        self.retries, self.backoff_s = retries, backoff_s
        self._http = httpx.Client(
            base_url=base_url.rstrip("/"),
            headers={"Authorization": f"Bearer {token}"},
            timeout=timeout_s,
            transport=transport,
        )

    def __enter__(self) -> Subcal:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Close the connection pool."""
        self._http.close()

    # --- transport --------------------------------------------------------------------------------
    def _request(self, method: str, path: str, **kwargs) -> httpx.Response:
        delay = self.backoff_s
        for attempt in range(self.retries + 1):
            response = self._http.request(method, path, **kwargs)
            if response.status_code != 503 or attempt == self.retries:
                break
            wait = float(response.headers.get("retry-after", delay))
            time.sleep(min(max(wait, delay), 60.0))
            delay *= 2
        if response.status_code >= 400:
            raise _error(response)
        return response

    def _json(self, method: str, path: str, **kwargs) -> Any:
        return self._request(method, path, **kwargs).json()

    # --- resources ---------------------------------------------------------------------------------
    def metrics(self) -> str:
        """The Prometheus metrics (text; open, counts only)."""
        return self._request("GET", "/metrics").text

    def health(self) -> dict:
        """Liveness and database status (no token needed)."""
        return self._json("GET", "/health")

    def presets(self) -> list[dict]:
        """Geometry presets with their workspaces."""
        return self._json("GET", "/v1/presets")

    def create_actuator(
        self,
        name: str,
        geometry: dict | str,
        priors: dict | None = None,
        condition_defaults: dict | None = None,
        required_accuracy_mm: float | None = None,
    ) -> dict:
        """Register an actuator (a Geometry document or a preset name; tolerance priors, 1 sigma;
        ``condition_defaults``: ``thermal_expansion_per_k``, ``reference_conditions`` of its calibrations;
        ``required_accuracy_mm``: the mean command error its use needs, which the quality gate holds an inadequate
        model's predicted accuracy to)."""
        body: dict[str, Any] = {"name": name, "geometry": geometry}
        if priors:
            body["priors"] = priors
        if condition_defaults:
            body["condition_defaults"] = condition_defaults
        if required_accuracy_mm is not None:
            body["required_accuracy_mm"] = required_accuracy_mm
        return self._json("POST", "/v1/actuators", json=body)

    def actuators(self, limit: int = 100, offset: int = 0) -> list[dict]:
        """Actuators, oldest first."""
        return self._json("GET", "/v1/actuators", params={"limit": limit, "offset": offset})

    def actuator(self, actuator_id: int) -> dict:
        """One actuator."""
        return self._json("GET", f"/v1/actuators/{actuator_id}")

    def upload_session(self, actuator_id: int, session: dict) -> dict:
        """Upload a Session document (its warnings are in the answer)."""
        return self._json("POST", f"/v1/actuators/{actuator_id}/sessions", json=session)

    def upload_csv(self, actuator_id: int, text: str, position_mm: float, orientation_deg: float, **query) -> dict:
        """Upload a CSV session with its 1-sigma noise (and e.g. ``columns=`` for a tracker export)."""
        params = {"position_mm": position_mm, "orientation_deg": orientation_deg, **query}
        return self._json(
            "POST",
            f"/v1/actuators/{actuator_id}/sessions",
            content=text.encode(),
            params=params,
            headers={"content-type": "text/csv"},
        )

    def sessions(self, actuator_id: int) -> list[dict]:
        """An actuator's sessions, newest first."""
        return self._json("GET", f"/v1/actuators/{actuator_id}/sessions")

    def session(self, session_id: int) -> dict:
        """A stored session with its parsed document."""
        return self._json("GET", f"/v1/sessions/{session_id}")

    def calibrate(
        self,
        session_id: int,
        options: dict | None = None,
        wait: bool = True,
        timeout: float = 600.0,
        poll_s: float = 0.2,
    ) -> dict:
        """Queue a calibration; with ``wait`` poll until it ends and return the job (``status``, ``result``).

        Raises:
            CalibrationTimeout: still not ended after ``timeout`` seconds.
        """
        job = self._json("POST", f"/v1/sessions/{session_id}/calibrations", json=options or {})
        return self._wait(job, wait, timeout, poll_s)

    def calibrate_sessions(
        self,
        actuator_id: int,
        session_ids: list[int],
        options: dict | None = None,
        wait: bool = True,
        timeout: float = 600.0,
        poll_s: float = 0.2,
    ) -> dict:
        """Queue one calibration of several sessions of an actuator (e.g. ``{"terms": ["gravity", "thermal"]}``).

        Raises:
            CalibrationTimeout: still not ended after ``timeout`` seconds.
        """
        body = {"sessions": session_ids, "options": options or {}}
        job = self._json("POST", f"/v1/actuators/{actuator_id}/calibrations", json=body)
        return self._wait(job, wait, timeout, poll_s)

    def _wait(self, job: dict, wait: bool, timeout: float, poll_s: float) -> dict:
        if not wait:
            return job
        deadline = time.monotonic() + timeout
        while True:
            doc = self.calibration(job["id"])
            if doc["status"] in ("succeeded", "failed"):
                return doc
            if time.monotonic() > deadline:
                raise CalibrationTimeout(408, "Timeout", f"calibration {job['id']} still {doc['status']}")
            time.sleep(poll_s)

    def calibration(self, calibration_id: int) -> dict:
        """A calibration job and, once ended, its result."""
        return self._json("GET", f"/v1/calibrations/{calibration_id}")

    def history(self, actuator_id: int) -> list[dict]:
        """An actuator's calibrations, newest first."""
        return self._json("GET", f"/v1/actuators/{actuator_id}/calibrations")

    def update_actuator(self, actuator_id: int, **fields) -> dict:
        """Correct an actuator's ``name``, ``priors``, ``condition_defaults`` or ``required_accuracy_mm`` (None
        clears); the change is kept in :meth:`changes`."""
        return self._json("PATCH", f"/v1/actuators/{actuator_id}", json=fields)

    def changes(self, actuator_id: int) -> list[dict]:
        """The corrections made to an actuator and its records, newest first."""
        return self._json("GET", f"/v1/actuators/{actuator_id}/changes")

    def remove_session(self, session_id: int, reason: str) -> dict:
        """Remove a session (erased if unused, else marked removed): ``{id, erased, used_by_calibrations}``."""
        return self._json("DELETE", f"/v1/sessions/{session_id}", params={"reason": reason})

    def cancel_calibration(self, calibration_id: int, reason: str) -> dict:
        """Cancel a queued or running calibration; the job, now ``cancelled``."""
        return self._json("POST", f"/v1/calibrations/{calibration_id}/cancel", params={"reason": reason})

    def report(self, calibration_id: int) -> str:
        """The HTML report."""
        return self._request("GET", f"/v1/calibrations/{calibration_id}/report").text

    def model(self, calibration_id: int, format: str = "json", reference_pose: list[float] | None = None) -> dict | str:
        """The calibrated model for a control system: ``json`` (a Geometry document, parsed), ``compensation``
        (the per-axis pose-correction table, parsed), or ``csv`` / ``yaml`` (text, with sigmas).

        ``reference_pose``: the compensation table's pose [x, y, z, roll, pitch, yaw] (mm, deg; default home).
        """
        params = {"format": format}
        if reference_pose is not None:
            params["reference_pose"] = ",".join(f"{v:.17g}" for v in reference_pose)
        response = self._request("GET", f"/v1/calibrations/{calibration_id}/model", params=params)
        return response.json() if format in ("json", "compensation") else response.text

    def inverse_kinematics(
        self,
        calibration_id: int,
        poses: list[list[float]],
        allow_outside_limits: bool = False,
        conditions: dict | None = None,
        approach: str = "sequence",
        previous_leg_lengths: list[float] | None = None,
    ) -> dict:
        """Leg commands for poses (mm, deg), checked against the declared stroke and workspace.

        ``conditions``: ``{"elevation_deg", "temperature_c"}`` to command a model with condition terms at
        (default: its reference conditions). ``approach`` (a model with the backlash term): ``sequence`` (the
        poses in order, each leg from its previous command; the first from ``previous_leg_lengths`` (mm) when
        given), ``below``, ``above`` or ``none`` (docs/estimator.md, "Leg-space terms").

        Returns:
            ``{"leg_lengths": [[6] ...] (mm), "limits": which limits were checked, "conditions": the conditions
            the commands are for and how they were chosen (models with condition terms), "leg_terms": the
            leg terms and the approach the commands assume (models with leg terms)}``.
        """
        body = {"poses": poses, "allow_outside_limits": allow_outside_limits, "approach": approach}
        if conditions is not None:
            body["conditions"] = conditions
        if previous_leg_lengths is not None:
            body["previous_leg_lengths"] = previous_leg_lengths
        return self._json("POST", f"/v1/calibrations/{calibration_id}/inverse-kinematics", json=body)

    def forward_kinematics(
        self,
        calibration_id: int,
        leg_lengths: list[list[float]],
        conditions: dict | None = None,
        allow_outside_limits: bool = False,
        approach: str = "sequence",
    ) -> dict:
        """Poses (mm, deg; null where unreachable) the calibrated model reaches with the legs (mm) at ``conditions``,
        the legs sent under ``approach`` (a model with the backlash term; as :meth:`inverse_kinematics`)."""
        body: dict = {"leg_lengths": leg_lengths, "allow_outside_limits": allow_outside_limits, "approach": approach}
        if conditions is not None:
            body["conditions"] = conditions
        return self._json("POST", f"/v1/calibrations/{calibration_id}/forward-kinematics", json=body)

    def validate(self, calibration_id: int, session_id: int, reregister: bool = False, in_sample: bool = False) -> dict:
        """Accuracy on a held-out session, stored with the calibration (``in_sample``: accept the calibration's own
        session as an in-sample check, stored as such)."""
        body = {"session_id": session_id, "reregister": reregister, "in_sample": in_sample}
        return self._json("POST", f"/v1/calibrations/{calibration_id}/validations", json=body)

    def register(self, calibration_id: int, session_id: int, estimate_target: bool = False) -> dict:
        """Re-register a moved tracker on a new tracker-frame session, the model fixed."""
        body = {"session_id": session_id, "estimate_target": estimate_target}
        return self._json("POST", f"/v1/calibrations/{calibration_id}/registrations", json=body)

    def drift(
        self,
        actuator_id: int,
        from_id: int | None = None,
        to_id: int | None = None,
        threshold_mm: float | None = None,
        threshold_deg: float | None = None,
    ) -> dict:
        """Drift between two calibrations (default: the newest and the previous comparable one); ``changed`` needs a
        significant change above the practical thresholds (default: the larger predicted command error)."""
        pairs = (
            ("from_id", from_id),
            ("to_id", to_id),
            ("threshold_mm", threshold_mm),
            ("threshold_deg", threshold_deg),
        )
        params = {k: v for k, v in pairs if v is not None}
        return self._json("GET", f"/v1/actuators/{actuator_id}/drift", params=params)

    def design(self, actuator_id: int, samples: int = 50, scale: float = 1.0, **options) -> dict:
        """A pose set worth measuring (mm, deg); ``conditions={"terms": [...], "elevation_range_deg": [lo, hi],
        "temperature_range_c": [lo, hi]}`` also recommends the conditions to measure at (docs/conditions.md)."""
        body = {"samples": samples, "scale": scale, **options}
        return self._json("POST", f"/v1/actuators/{actuator_id}/designs", json=body)

    # --- live campaigns (docs/live-campaign.md) -----------------------------------------------------------------
    def start_campaign(self, actuator_id: int, noise: dict, **plan) -> dict:
        """Start a live campaign: ``noise`` {position_mm, orientation_deg}, ``target_position_mm`` and/or
        ``target_orientation_deg``, ``max_poses``, ``batch``, ``frame``, ``conditions``, ``options``. The answer's
        ``answer.next_poses`` (mm, deg) are the first poses to measure."""
        return self._json("POST", f"/v1/actuators/{actuator_id}/campaigns", json={"noise": noise, **plan})

    def add_measurements(self, campaign_id: int, samples: list[dict]) -> dict:
        """Post measured samples ``[{"leg_lengths": [6] mm, "pose": [6] mm, deg}, ...]``; returns the campaign with
        its new ``answer`` (predicted accuracy, suspect samples, ``next_poses``, ``done``, ``reason``)."""
        return self._json("POST", f"/v1/campaigns/{campaign_id}/measurements", json={"samples": samples})

    def campaign(self, campaign_id: int) -> dict:
        """A campaign with its last answer and history."""
        return self._json("GET", f"/v1/campaigns/{campaign_id}")

    def campaigns(self, actuator_id: int) -> list[dict]:
        """The actuator's campaigns, newest first."""
        return self._json("GET", f"/v1/actuators/{actuator_id}/campaigns")

    def finish_campaign(self, campaign_id: int, wait: bool = True, timeout: float = 600.0, poll_s: float = 0.2) -> dict:
        """Store the measurements as a session and calibrate it; with ``wait`` the ended job (and ``session_id``)."""
        accepted = self._json("POST", f"/v1/campaigns/{campaign_id}/finish")
        job = self._wait(accepted, wait, timeout, poll_s)
        return {**job, "session_id": accepted["session_id"]}


def _error(response: httpx.Response) -> SubcalError:
    try:
        doc = response.json()
    except ValueError:
        doc = {}
    if not isinstance(doc, dict):
        doc = {}
    return SubcalError(
        response.status_code,
        str(doc.get("title", response.reason_phrase)),
        str(doc.get("detail", response.text[:200])),
        doc.get("field"),
    )
