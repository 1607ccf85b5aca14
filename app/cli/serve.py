"""``subcal serve`` and ``subcal worker``: process entry points of the service."""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import sys


def _refused_database(settings) -> str | None:
    """The reason the configured database cannot be used (one line), or None."""
    from app.db.session import DatabaseRefused, check_database, make_engine

    engine = make_engine(settings.resolved_database_url, settings.db_lock_timeout_s)
    try:
        check_database(engine)
    except DatabaseRefused as exc:
        return str(exc)
    except Exception as exc:  # psycopg.OperationalError: unreachable, no such database, wrong password
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        return f"cannot use the database {engine.url.render_as_string(hide_password=True)}: {first}"
    finally:
        engine.dispose()
    return None


def serve(host: str, port: int) -> int:
    """Run the REST service with uvicorn (blocks). Returns the exit code (2: the database is refused)."""
    import uvicorn

    from app.core.config import get_settings
    from app.core.connections import KEEP_ALIVE_S, HeaderDeadlineProtocol
    from app.main import create_app

    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    os.umask(0o077)  # the database, its journal and the token are the owner's only
    settings = get_settings()
    if (reason := _refused_database(settings)) is not None:
        logging.getLogger("subcal").error("not starting: %s", reason)
        print(f"subcal: error: {reason}", file=sys.stderr)
        return 2
    app = create_app()
    HeaderDeadlineProtocol.header_timeout_s = settings.header_timeout_s
    HeaderDeadlineProtocol.max_connections = settings.max_connections
    HeaderDeadlineProtocol.per_client = min(settings.max_connections_per_client, settings.max_connections)
    log = logging.getLogger("subcal")
    url = f"http://{host}:{port}"
    log.info("starting on %s", url)

    class Server(uvicorn.Server):
        async def startup(self, sockets=None) -> None:
            await super().startup(sockets)
            if self.started:  # the app's start-up is done and the socket accepts: only now "ready"
                log.info("ready on %s (API documentation at %s/docs)", url, url)

    config = uvicorn.Config(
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
    Server(config).run()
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
    if (reason := _refused_database(settings)) is not None:
        print(f"subcal: error: {reason}", file=sys.stderr)
        return 2
    settings.data_dir.mkdir(parents=True, exist_ok=True)
    engine = make_engine(settings.resolved_database_url, settings.db_lock_timeout_s)
    upgrade_schema(engine)
    dispatcher = Dispatcher(settings, make_sessionmaker(engine))
    signal.signal(signal.SIGTERM, lambda *_: dispatcher._stop.set())
    logging.getLogger("subcal").info("worker %s started on %s", dispatcher.worker_id, engine.dialect.name)
    with contextlib.suppress(KeyboardInterrupt):
        dispatcher.run_forever()
    return 0
