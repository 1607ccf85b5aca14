"""RFC 9457 problem documents for every error the API returns (never a traceback)."""

from __future__ import annotations

import logging
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException

from app.documents import DocumentError
from app.jobs.queue import QueueFull
from kinematics.errors import InputError

log = logging.getLogger("subcal.api")
PROBLEM = "application/problem+json"


def problem(
    status: int, title: str, detail: str, field: str | None = None, headers: dict | None = None
) -> JSONResponse:
    """A problem+json response."""
    body: dict[str, Any] = {"type": "about:blank", "title": title, "status": status, "detail": detail}
    if field is not None:
        body["field"] = field
    return JSONResponse(body, status_code=status, media_type=PROBLEM, headers=headers)


def json_path(loc: tuple | list) -> str:
    """Pydantic location ``('body', 'samples', 3, 'pose')`` as ``samples[3].pose``."""
    out = ""
    for part in loc:
        if part in ("body", "query", "path", "header"):
            continue
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += f".{part}" if out else str(part)
    return out


def install(app: FastAPI) -> None:
    """Register the exception handlers."""

    @app.exception_handler(InputError)
    async def _input_error(_request: Request, exc: InputError):
        return problem(422, "Invalid input", str(exc), exc.field)

    @app.exception_handler(DocumentError)
    async def _document_error(_request: Request, exc: DocumentError):
        return problem(422, "Invalid input", f"{exc.field}: {exc.message}" if exc.field else exc.message, exc.field)

    @app.exception_handler(RequestValidationError)
    async def _validation_error(_request: Request, exc: RequestValidationError):
        errors = exc.errors()
        first = errors[0] if errors else {"loc": (), "msg": "invalid request"}
        field = json_path(first.get("loc", ()))
        detail = f"{field}: {first.get('msg')}" if field else str(first.get("msg"))
        if len(errors) > 1:
            detail += f" (and {len(errors) - 1} more)"
        return problem(422, "Invalid input", detail, field or None)

    @app.exception_handler(StarletteHTTPException)
    async def _http_error(_request: Request, exc: StarletteHTTPException):
        title = {
            401: "Unauthorized",
            404: "Not found",
            405: "Method not allowed",
            413: "Payload too large",
            415: "Unsupported media type",
        }.get(exc.status_code, "Error")
        return problem(exc.status_code, title, str(exc.detail), headers=getattr(exc, "headers", None))

    @app.exception_handler(QueueFull)
    async def _queue_full(_request: Request, _exc: QueueFull):
        return problem(503, "Queue full", "the calibration queue is full; retry later", headers={"Retry-After": "10"})

    @app.exception_handler(Exception)
    async def _unexpected(_request: Request, exc: Exception):
        log.exception("unhandled error")
        return problem(500, "Internal error", "an unexpected error occurred; it has been logged")
