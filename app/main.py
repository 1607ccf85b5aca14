"""The FastAPI application factory (the REST API of README.md and docs/campaign.md)."""

from __future__ import annotations

import logging
from contextlib import asynccontextmanager

from fastapi import FastAPI
from fastapi.middleware.cors import CORSMiddleware

from app.api import problems
from app.api.main import api_router
from app.api.openapi import install_docs, install_openapi, operation_id
from app.api.routes import health, ui
from app.core.config import Settings, get_settings
from app.core.logging import configure_logging
from app.core.metrics import Metrics
from app.core.middleware import AuthMiddleware, BodyLimitMiddleware, HeadMiddleware, ObserveMiddleware, values_for
from app.core.security import load_or_create_token
from app.db.session import make_engine, make_sessionmaker, upgrade_schema
from app.jobs import queue
from app.jobs.interactive import InteractivePool
from kinematics import __version__

log = logging.getLogger("subcal")

DESCRIPTION = """Calibration of Stewart-platform subreflector actuators.

Units everywhere: **millimetres and degrees**. Poses are `[x, y, z, roll, pitch, yaw]`
(ZYX Euler angles). Every `/v1` call needs `Authorization: Bearer <token>`.
Errors are `application/problem+json` documents whose `detail` names the field
and the sample index.
"""


def create_app(settings: Settings | None = None) -> FastAPI:
    """Build the app: database, token, job dispatcher (in the lifespan), routers, middleware, error handlers."""
    settings = settings or get_settings()
    configure_logging(settings.log_level)
    app = FastAPI(
        title="subcal",
        version=__version__,
        description=DESCRIPTION,
        lifespan=_lifespan(settings),
        openapi_tags=[{"name": t} for t in ("health", "presets", "actuators", "sessions", "calibrations")],
        generate_unique_id_function=operation_id,
        docs_url=None,  # served from a package by install_docs, not from a CDN
        redoc_url=None,
    )
    app.state.settings = settings
    app.state.metrics = Metrics()
    problems.install(app)
    app.include_router(health.router)
    app.include_router(api_router)
    app.include_router(ui.router)
    app.add_middleware(
        BodyLimitMiddleware,
        max_bytes=settings.max_body_bytes,
        body_timeout_s=settings.body_timeout_s,
        max_values=values_for(settings.max_samples),
    )
    app.add_middleware(AuthMiddleware, token_of=_served_token)  # before any body is read
    app.add_middleware(HeadMiddleware)  # HEAD runs the GET route (auth included), without the body
    app.add_middleware(ObserveMiddleware, metrics=app.state.metrics)  # outermost: sees every answer
    if settings.cors_origins:
        app.add_middleware(
            CORSMiddleware,
            allow_origins=settings.cors_origins,
            allow_methods=["*"],
            allow_headers=["Authorization", "Content-Type"],
        )
    install_openapi(app)
    install_docs(app)
    return app


def _served_token(app: FastAPI | None) -> str | None:
    """The token the app checks: the ``get_token`` dependency (tests override it), or None before start-up."""
    from app.api.deps import get_token

    if app is None:
        return None
    override = app.dependency_overrides.get(get_token)
    if override is not None:
        return override()
    return getattr(app.state, "api_token", None)


def secure_data_dir(settings: Settings) -> None:
    """Create the data directory as the owner's only (0700); tighten an existing one and its SQLite files."""
    import os
    import stat

    data_dir = settings.data_dir
    data_dir.mkdir(parents=True, exist_ok=True, mode=0o700)
    if stat.S_IMODE(data_dir.stat().st_mode) & 0o077:
        os.chmod(data_dir, 0o700)
        log.warning("data directory %s was open to others; set to 0700", data_dir)
    for name in ("subcal.db", "subcal.db-wal", "subcal.db-shm"):
        path = data_dir / name
        if path.exists() and stat.S_IMODE(path.stat().st_mode) & 0o077:
            os.chmod(path, 0o600)


def _lifespan(settings: Settings):
    """Start-up and shut-down: database and schema, token, job dispatcher, interactive pool."""

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        secure_data_dir(settings)
        engine = make_engine(settings.resolved_database_url, settings.db_lock_timeout_s)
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
        log.info("subcal %s started (database %s, %d workers)", __version__, engine.dialect.name, settings.workers)
        try:
            yield
        finally:
            if dispatcher is not None:
                dispatcher.stop()
            app.state.interactive.close()
            engine.dispose()

    return lifespan
