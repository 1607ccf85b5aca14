"""The FastAPI application factory (SPEC section 5)."""

from __future__ import annotations

import json
import logging
import time
import uuid
from contextlib import asynccontextmanager

from fastapi import FastAPI
from fastapi.middleware.cors import CORSMiddleware
from fastapi.openapi.utils import get_openapi
from fastapi.routing import APIRoute
from pydantic.json_schema import models_json_schema

from app.api import problems
from app.api.main import api_router
from app.api.routes import health, ui
from app.core.config import Settings, get_settings
from app.core.metrics import Metrics
from app.core.security import load_or_create_token
from app.db.session import make_engine, make_sessionmaker, upgrade_schema
from app.jobs import queue
from app.jobs.interactive import InteractivePool
from app.schemas import Problem, SessionCreate
from kinematics import __version__

log = logging.getLogger("subcal")
access_log = logging.getLogger("subcal.access")

DESCRIPTION = """Calibration of Stewart-platform subreflector actuators.

Units everywhere: **millimetres and degrees**. Poses are `[x, y, z, roll, pitch, yaw]`
(ZYX Euler angles). Every `/v1` call needs `Authorization: Bearer <token>`.
Errors are `application/problem+json` documents whose `detail` names the field
and the sample index.
"""


# Every /v1 operation may answer with these problem documents (RFC 9457).
PROBLEM_RESPONSES = {
    "400": "malformed request",
    "401": "missing or wrong bearer token",
    "404": "no such resource",
    "409": "conflict (name taken, or the calibration is not succeeded yet)",
    "413": "body too large",
    "415": "unsupported content type",
    "422": "invalid input: the detail names the field and the sample index",
    "503": "queue full (Retry-After)",
}


class JsonFormatter(logging.Formatter):
    """One JSON object per log line (structured logs)."""

    def format(self, record: logging.LogRecord) -> str:
        doc = {
            "time": self.formatTime(record),
            "level": record.levelname,
            "logger": record.name,
            "message": record.getMessage(),
        }
        doc.update(getattr(record, "fields", {}))
        if record.exc_info:
            doc["exception"] = self.formatException(record.exc_info)
        return json.dumps(doc)


def configure_logging(level: str) -> None:
    """JSON logs on stderr for the subcal loggers."""
    root = logging.getLogger("subcal")
    if not any(isinstance(h.formatter, JsonFormatter) for h in root.handlers):
        handler = logging.StreamHandler()
        handler.setFormatter(JsonFormatter())
        root.addHandler(handler)
    root.setLevel(level)
    root.propagate = False


class BodyLimitMiddleware:
    """Reject bodies above ``max_bytes`` with 413, by header or while streaming."""

    def __init__(self, app, max_bytes: int):
        self.app, self.max_bytes = app, max_bytes

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        headers = dict(scope.get("headers") or [])
        length = headers.get(b"content-length")
        if length is not None and length.isdigit() and int(length) > self.max_bytes:
            return await self._reject(send)
        seen = 0

        async def limited_receive():
            nonlocal seen
            message = await receive()
            if message["type"] == "http.request":
                seen += len(message.get("body", b""))
                if seen > self.max_bytes:
                    raise _BodyTooLarge
            return message

        try:
            await self.app(scope, limited_receive, send)
        except _BodyTooLarge:
            await self._reject(send)

    async def _reject(self, send):
        body = json.dumps(
            {
                "type": "about:blank",
                "title": "Payload too large",
                "status": 413,
                "detail": f"request body exceeds the limit of {self.max_bytes} bytes",
            }
        ).encode()
        await send(
            {
                "type": "http.response.start",
                "status": 413,
                "headers": [
                    (b"content-type", b"application/problem+json"),
                    (b"content-length", str(len(body)).encode()),
                ],
            }
        )
        await send({"type": "http.response.body", "body": body})


class _BodyTooLarge(Exception):
    pass


def operation_id(route: APIRoute) -> str:
    """Operation ids from tag and route name (``actuators-create_actuator``), as the full-stack template does."""
    return f"{route.tags[0]}-{route.name}" if route.tags else route.name


def create_app(settings: Settings | None = None) -> FastAPI:
    """Build the app: database, token, job dispatcher (in the lifespan), routers, error handlers."""
    settings = settings or get_settings()
    configure_logging(settings.log_level)

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        settings.data_dir.mkdir(parents=True, exist_ok=True)
        engine = make_engine(settings.resolved_database_url)
        upgrade_schema(engine)
        app.state.engine = engine
        app.state.sessionmaker = make_sessionmaker(engine)
        app.state.api_token = load_or_create_token(settings.data_dir, settings.api_token)
        dispatcher = None
        if settings.run_workers:
            from app.jobs.dispatcher import Dispatcher

            if engine.dialect.name == "sqlite":
                # embedded workers died with the previous server process
                requeued = queue.requeue_stale(app.state.sessionmaker, settings.job_lease_s, everything=True)
                if requeued:
                    log.warning("re-queued %d jobs that were running when the server stopped", requeued)
            dispatcher = Dispatcher(settings, app.state.sessionmaker, on_finished=app.state.metrics.job_finished)
            dispatcher.start()
        app.state.dispatcher = dispatcher
        app.state.interactive = InteractivePool()
        log.info("subcal %s ready (database %s, %d workers)", __version__, engine.dialect.name, settings.workers)
        try:
            yield
        finally:
            if dispatcher is not None:
                dispatcher.stop()
            app.state.interactive.close()
            engine.dispose()

    app = FastAPI(
        title="subcal",
        version=__version__,
        description=DESCRIPTION,
        lifespan=lifespan,
        openapi_tags=[{"name": t} for t in ("health", "presets", "actuators", "sessions", "calibrations")],
        generate_unique_id_function=operation_id,
    )
    app.state.settings = settings
    app.state.metrics = Metrics()
    problems.install(app)

    app.include_router(health.router)
    app.include_router(api_router)
    app.include_router(ui.router)

    @app.middleware("http")
    async def observe(request, call_next):
        request_id = uuid.uuid4().hex[:12]
        t0 = time.perf_counter()
        response = await call_next(request)
        seconds = time.perf_counter() - t0
        route = request.scope.get("route")
        route_path = getattr(route, "path", "unmatched")
        metrics = app.state.metrics
        metrics.requests.labels(request.method, route_path, str(response.status_code)).inc()
        metrics.request_seconds.labels(route_path).observe(seconds)
        # never the Authorization header, the cookie or the body
        access_log.info(
            "request",
            extra={
                "fields": {
                    "request_id": request_id,
                    "method": request.method,
                    "path": request.url.path,
                    "status": response.status_code,
                    "duration_ms": round(seconds * 1e3, 2),
                    "client": request.client.host if request.client else None,
                }
            },
        )
        response.headers["X-Request-ID"] = request_id
        return response

    app.add_middleware(BodyLimitMiddleware, max_bytes=settings.max_body_bytes)
    if settings.cors_origins:
        app.add_middleware(
            CORSMiddleware,
            allow_origins=settings.cors_origins,
            allow_methods=["*"],
            allow_headers=["Authorization", "Content-Type"],
        )

    def openapi():
        if app.openapi_schema:
            return app.openapi_schema
        schema = get_openapi(
            title=app.title, version=app.version, description=app.description, routes=app.routes, tags=app.openapi_tags
        )
        _, defs = models_json_schema(
            [(SessionCreate, "validation"), (Problem, "serialization")], ref_template="#/components/schemas/{model}"
        )
        components = schema.setdefault("components", {})
        components.setdefault("schemas", {}).update(defs.get("$defs", {}))
        components["schemas"].pop("HTTPValidationError", None)
        components["schemas"].pop("ValidationError", None)
        components.setdefault("securitySchemes", {})["bearer"] = {"type": "http", "scheme": "bearer"}
        problem_content = {"application/problem+json": {"schema": {"$ref": "#/components/schemas/Problem"}}}
        for path, methods in schema["paths"].items():
            if not path.startswith("/v1"):
                continue
            for op in methods.values():
                op["security"] = [{"bearer": []}]
                responses = op.setdefault("responses", {})
                for status, why in PROBLEM_RESPONSES.items():
                    responses[status] = {"description": why, "content": problem_content}
        app.openapi_schema = schema
        return schema

    app.openapi = openapi
    return app
