"""RFC 9457 problem documents for every error the API returns (never a traceback)."""

from __future__ import annotations

import logging
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from sqlalchemy.exc import SQLAlchemyError
from starlette.exceptions import HTTPException as StarletteHTTPException

from app.db.session import storage_fault
from app.jobs.interactive import InteractiveBusy, InteractiveTimeout
from app.jobs.queue import QueueFull
from kinematics.errors import InputError, validation_message
from kinematics.geometry import Geometry

log = logging.getLogger("subcal.api")
PROBLEM = "application/problem+json"
TITLES = {
    303: "See other",
    400: "Bad request",
    401: "Unauthorized",
    404: "Not found",
    405: "Method not allowed",
    409: "Conflict",
    413: "Payload too large",
    415: "Unsupported media type",
    503: "Service unavailable",
    507: "Insufficient storage",
}
RETRY_AFTER_STORAGE_S = 5


def problem(
    status: int, title: str, detail: str, field: str | None = None, headers: dict | None = None
) -> JSONResponse:
    """A problem+json response."""
    body: dict[str, Any] = {"type": "about:blank", "title": title, "status": status, "detail": detail}
    if field is not None:
        body["field"] = field
    return JSONResponse(body, status_code=status, media_type=PROBLEM, headers=headers)


def json_path(loc: tuple | list) -> str:
    """Pydantic location ``('body', 'samples', 3, 'pose')`` as ``samples[3].pose``.

    Union branch tags (``'euler'``, ``'PoseQuaternion'``) are not JSON fields and are dropped.
    """
    out = ""
    for part in loc:
        if part in ("body", "query", "path", "header", "euler", "quaternion", "rotation"):
            continue
        if isinstance(part, str) and part[:1].isupper():  # a model name inside a union
            continue
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += f".{part}" if out else str(part)
    return out


def validation_input_error(errors: list[dict[str, Any]]) -> InputError:
    """The first of pydantic's errors as an InputError: JSON path, message, unknown fields listed together."""
    if not errors:
        return InputError("", "invalid request")
    first = errors[0]
    loc = tuple(first.get("loc", ()))
    if first.get("type") == "extra_forbidden":
        parent = loc[:-1]
        extra = sorted(
            str(e["loc"][-1]) for e in errors if e.get("type") == "extra_forbidden" and tuple(e["loc"][:-1]) == parent
        )
        return InputError(json_path(parent), f"unknown fields {extra}")
    message = validation_message(first)
    if len(errors) > 1:
        message += f" (and {len(errors) - 1} more)"
    return InputError(json_path(loc), message)


def kernel_geometry_error(exc: RequestValidationError) -> InputError | None:
    """The kernel's own message for a body whose ``geometry`` has the wrong shape (the CLI's words for the same
    mistake: "expected shape [6, 3] in mm, got [5, 3]", not pydantic's "List should have at least 6 items ...
    (and 7 more)"), or None for any other error or when the kernel accepts the geometry."""
    errors = list(exc.errors())
    body = getattr(exc, "body", None)
    if not errors or not isinstance(body, dict) or tuple(errors[0].get("loc", ()))[:2] != ("body", "geometry"):
        return None
    if errors[0].get("type") not in ("too_short", "too_long"):
        return None  # a wrong value: pydantic's path names the element (platform_joints[0][0]), keep it
    geometry = body.get("geometry")
    if not isinstance(geometry, dict) or "preset" in geometry:
        return None
    try:
        Geometry.from_dict(geometry, "geometry")
    except InputError as kernel:
        return kernel
    except (TypeError, ValueError):
        return None
    return None


def install(app: FastAPI) -> None:
    """Register the exception handlers."""

    @app.exception_handler(InputError)
    async def _input_error(_request: Request, exc: InputError):
        return problem(422, "Invalid input", str(exc), exc.field)

    @app.exception_handler(RequestValidationError)
    async def _validation_error(_request: Request, exc: RequestValidationError):
        err = kernel_geometry_error(exc) or validation_input_error(list(exc.errors()))
        return problem(422, "Invalid input", str(err), err.field or None)

    @app.exception_handler(StarletteHTTPException)
    async def _http_error(_request: Request, exc: StarletteHTTPException):
        title = TITLES.get(exc.status_code, "Error")
        return problem(exc.status_code, title, str(exc.detail), headers=getattr(exc, "headers", None))

    @app.exception_handler(QueueFull)
    async def _queue_full(_request: Request, _exc: QueueFull):
        return problem(503, "Queue full", "the calibration queue is full; retry later", headers={"Retry-After": "10"})

    @app.exception_handler(InteractiveBusy)
    async def _busy(_request: Request, exc: InteractiveBusy):
        return problem(503, "Service unavailable", str(exc), headers={"Retry-After": str(exc.retry_after_s)})

    @app.exception_handler(InteractiveTimeout)
    async def _timeout(_request: Request, exc: InteractiveTimeout):
        return problem(503, "Service unavailable", str(exc), headers={"Retry-After": "30"})

    @app.exception_handler(SQLAlchemyError)
    async def _storage(_request: Request, exc: SQLAlchemyError):
        if (fault := storage_fault(exc)) is None:
            log.exception("unhandled storage error")
            return problem(500, "Internal error", "an unexpected error occurred; it has been logged")
        status, detail = fault
        log.warning("storage fault: %s (%s)", detail, type(exc).__name__)
        headers = {"Retry-After": str(RETRY_AFTER_STORAGE_S)} if status == 503 else None
        return problem(status, TITLES.get(status, "Error"), detail, headers=headers)

    @app.exception_handler(Exception)
    async def _unexpected(_request: Request, exc: Exception):
        log.exception("unhandled error")
        return problem(500, "Internal error", "an unexpected error occurred; it has been logged")
