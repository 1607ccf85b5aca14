"""``subcal serve`` and ``subcal worker``: process entry points of the service."""

from __future__ import annotations

import contextlib
import logging
import os
import signal


def serve(host: str, port: int) -> int:
    """Run the REST service with uvicorn (blocks). Returns the exit code."""
    import uvicorn

    from app.core.config import get_settings
    from app.core.connections import KEEP_ALIVE_S, HeaderDeadlineProtocol
    from app.main import create_app

    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    os.umask(0o077)  # the database, its journal and the token are the owner's only
    app = create_app()
    settings = get_settings()
    HeaderDeadlineProtocol.header_timeout_s = settings.header_timeout_s
    logging.getLogger("subcal").info("listening on http://%s:%d (API documentation at /docs)", host, port)
    uvicorn.run(
        app,
        host=host,
        port=port,
        log_level="warning",
        access_log=False,
        http=HeaderDeadlineProtocol,  # request headers within 10 s (an idle or trickling client is closed)
        timeout_keep_alive=KEEP_ALIVE_S,
        limit_concurrency=settings.max_connections,
        h11_max_incomplete_event_size=64 * 1024,  # request line and headers at most 64 KiB
    )
    return 0


def run_worker() -> int:
    """Run the job worker loop on the configured database (blocks until SIGTERM/SIGINT)."""
    from app.core.config import get_settings
    from app.core.logging import configure_logging
    from app.db.session import make_engine, make_sessionmaker, upgrade_schema
    from app.jobs.dispatcher import Dispatcher

    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    os.umask(0o077)
    settings = get_settings()
    configure_logging(settings.log_level)
    settings.data_dir.mkdir(parents=True, exist_ok=True)
    engine = make_engine(settings.resolved_database_url)
    upgrade_schema(engine)
    dispatcher = Dispatcher(settings, make_sessionmaker(engine))
    signal.signal(signal.SIGTERM, lambda *_: dispatcher._stop.set())
    logging.getLogger("subcal").info("worker %s started on %s", dispatcher.worker_id, engine.dialect.name)
    with contextlib.suppress(KeyboardInterrupt):
        dispatcher.run_forever()
    return 0
