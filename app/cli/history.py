"""``subcal history --server URL ACTUATOR``: an actuator's calibrations and corrections, read from a server.

The table an operator reads before acting: each calibration's date, status, predicted command accuracy, whether
it meets the actuator's requirement, whether the model describes the data, and the corrections made to the
actuator and its records (fields changed, sessions removed, calibrations cancelled) with their reasons.
"""

from __future__ import annotations

import argparse
import os

from app.cli.errors import DocumentError
from app.cli.files import write_json

TOKEN_ENV = "SUBCAL_API_TOKEN"  # the server's own setting: the same variable on both sides


def _figure(value, digits: str = ".4f") -> str:
    return "-" if value is None else format(value, digits)


def _yes(value) -> str:
    return {True: "yes", False: "NO", None: "-"}[value]


def _actuator(api, key: str) -> dict:
    """The actuator by id or by name."""
    from app.client import SubcalError

    if key.isdigit():
        try:
            return api.actuator(int(key))
        except SubcalError as exc:
            raise DocumentError("ACTUATOR", "", exc.detail) from None
    named = [a for a in api.actuators(limit=1000) if a["name"] == key]
    if not named:
        raise DocumentError("ACTUATOR", "", f"no actuator named {key!r} on the server (give its name or id)")
    return named[0]


def history_text(actuator: dict, calibrations: list[dict], changes: list[dict]) -> str:
    """The table for a person (mm): calibrations newest first, then the corrections."""
    required = actuator.get("required_accuracy_mm")
    lines = [
        f"actuator {actuator['id']} {actuator['name']!r}; required accuracy "
        + (f"{required:g} mm" if required else "not declared"),
        f"{'id':>5}  {'created (UTC)':<17} {'status':<10} {'sessions':<10} {'predicted mm':>12} {'required':>8} "
        f"{'meets':>5} {'adequate':>8}",
    ]
    for c in calibrations:
        sessions = ",".join(map(str, c.get("session_ids") or [c["session_id"]]))
        lines.append(
            f"{c['id']:>5}  {c['created_at'][:16].replace('T', ' '):<17} {c['status']:<10} {sessions:<10} "
            f"{_figure(c.get('predicted_position_mm')):>12} {_figure(c.get('required_position_mm'), 'g'):>8} "
            f"{_yes(c.get('meets_requirement')):>5} {_yes(c.get('model_adequate')):>8}"
        )
    if not calibrations:
        lines.append("  (no calibration yet)")
    lines.append("corrections:" if changes else "corrections: none")
    for change in changes:
        detail = change["detail"]
        what = "; ".join(
            f"{k}: {v[0]!r} -> {v[1]!r}" if isinstance(v, list) and len(v) == 2 and k != "used_by_calibrations" else
            f"{k}: {v}"
            for k, v in detail.items()
        )  # fmt: skip
        lines.append(f"  {change['at'][:16].replace('T', ' ')}  {change['kind']} ({change['target']}): {what}")
    return "\n".join(lines)


def cmd_history(args: argparse.Namespace) -> int:
    """Print (or ``--json``: write) an actuator's history from a server."""
    import httpx

    from app.client import Subcal, SubcalError

    token = args.token or os.environ.get(TOKEN_ENV)
    if not token:
        raise DocumentError("--token", "", f"give the server's API token with --token or {TOKEN_ENV}")
    try:
        with Subcal(args.server, token, retries=2) as api:
            actuator = _actuator(api, args.actuator)
            calibrations, changes = api.history(actuator["id"]), api.changes(actuator["id"])
    except SubcalError as exc:
        raise DocumentError("--server", "", f"{args.server} answered {exc}") from None
    except httpx.TransportError as exc:  # refused, unreachable, DNS, timed out
        raise DocumentError("--server", "", f"cannot reach {args.server}: {exc}") from None
    if args.json:
        write_json({"actuator": actuator, "calibrations": calibrations, "changes": changes}, "-")
    else:
        print(history_text(actuator, calibrations, changes))
    return 0
