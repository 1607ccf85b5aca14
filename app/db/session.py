"""Database engine and schema migrations (SQLite in WAL mode by default, PostgreSQL by URL)."""

from __future__ import annotations

import time
from pathlib import Path

from sqlalchemy import Engine, create_engine, event, text
from sqlalchemy.orm import sessionmaker

from app.core.formats import dump_stored_json, load_stored_json

MIGRATIONS = Path(__file__).resolve().parent / "migrations"


LOCK_TIMEOUT_S = 5.0  # default of SUBCAL_DB_LOCK_TIMEOUT_S
MIGRATION_LOCK_KEY = 0x5C0BCA1  # PostgreSQL advisory lock of schema migrations ("subcal")
MIGRATION_WAIT_S = 300.0  # a process waits this long for another's migration (a data migration takes a while)


def make_engine(url: str, lock_timeout_s: float = LOCK_TIMEOUT_S) -> Engine:
    """An engine for ``url``; SQLite gets WAL, a busy timeout and foreign keys.

    ``lock_timeout_s``: how long a statement waits for a lock another process holds (SQLite's busy
    timeout, PostgreSQL's ``lock_timeout``) and a request waits for a pooled connection; then the
    storage error is raised and the API answers 503 with Retry-After (:func:`storage_fault`).
    """
    if url.startswith("sqlite"):
        engine = create_engine(
            url,
            connect_args={"check_same_thread": False, "timeout": lock_timeout_s},
            pool_pre_ping=True,
            pool_timeout=lock_timeout_s,
            json_deserializer=load_stored_json,
            json_serializer=dump_stored_json,
        )
        busy_ms = int(lock_timeout_s * 1000)

        @event.listens_for(engine, "connect")
        def _sqlite_pragmas(dbapi_connection, _record):
            cursor = dbapi_connection.cursor()
            cursor.execute(f"PRAGMA busy_timeout={busy_ms}")
            _set_wal(cursor, lock_timeout_s)
            cursor.execute("PRAGMA synchronous=NORMAL")
            cursor.execute("PRAGMA foreign_keys=ON")
            cursor.close()

        return engine
    return create_engine(
        url,
        pool_pre_ping=True,
        pool_size=10,
        max_overflow=20,
        pool_timeout=lock_timeout_s,
        connect_args={"options": f"-c lock_timeout={int(lock_timeout_s * 1000)}"},
        json_deserializer=load_stored_json,
        json_serializer=dump_stored_json,
    )


def _set_wal(cursor, timeout_s: float) -> None:
    """``PRAGMA journal_mode=WAL``, tried again while another process holds the new file's lock: switching the
    journal takes an exclusive lock and answers "database is locked" at once, without the busy handler (two
    servers starting together on one new file: 1 start in 5 failed so)."""
    import sqlite3

    deadline = time.monotonic() + timeout_s
    while True:
        try:
            cursor.execute("PRAGMA journal_mode=WAL")
            return
        except sqlite3.OperationalError as exc:
            if "locked" not in str(exc) or time.monotonic() > deadline:
                raise
            time.sleep(0.05)


def storage_fault(exc: BaseException) -> tuple[int, str] | None:
    """(HTTP status, detail) for a storage fault that is the database's state, not a bug: 503 for a
    database locked by another process or a pool with no free connection within the lock timeout, 507 for a
    full disk; None for anything else. The request's transaction was rolled back: nothing half-written."""
    from sqlalchemy.exc import DBAPIError
    from sqlalchemy.exc import TimeoutError as PoolTimeout

    if isinstance(exc, PoolTimeout):
        return 503, "every database connection is busy; retry shortly"
    if not isinstance(exc, DBAPIError):
        return None
    text = str(exc.orig).lower()
    code = getattr(exc.orig, "sqlstate", None) or getattr(exc.orig, "pgcode", None)
    if code == "53100" or "disk is full" in text or "no space left" in text:
        return 507, "the database's disk is full; nothing was stored: free space and retry"
    if code in ("55P03", "40P01", "40001") or "database is locked" in text or "database is busy" in text:
        return 503, "the database is locked by another process; nothing was stored: retry shortly"
    return None


class DatabaseRefused(Exception):
    """The configured database cannot hold subcal's documents (a message for the operator, no traceback)."""


def check_database(engine: Engine) -> None:
    """Refuse a PostgreSQL database whose encoding is not UTF-8 (SQL_ASCII stores bytes unchecked: names
    and metadata would come back as other text, or not at all).

    Raises:
        DatabaseRefused: naming the database, its encoding and how to create a UTF-8 one.
    """
    if engine.dialect.name != "postgresql":
        return
    import psycopg

    # psycopg itself, not the engine: on a SQL_ASCII database text comes back as bytes, which SQLAlchemy's
    # first-connect checks cannot read (a TypeError, not this message)
    args = engine.url.translate_connect_args(username="user", database="dbname")
    with psycopg.connect(**args, **dict(engine.url.query), connect_timeout=10) as connection:
        encoding = connection.info.parameter_status("server_encoding") or "unknown"
    if encoding.upper() not in ("UTF8", "UTF-8"):
        name = engine.url.database
        raise DatabaseRefused(
            f"database {name!r} has encoding {encoding}; subcal stores UTF-8 text: create it with "
            f"createdb -E UTF8 -T template0 {name} (or initdb -E UTF8) and set SUBCAL_DATABASE_URL to it"
        )


def make_sessionmaker(engine: Engine) -> sessionmaker:
    """Session factory bound to ``engine`` (objects stay readable after commit)."""
    return sessionmaker(bind=engine, expire_on_commit=False)


def upgrade_schema(engine: Engine) -> None:
    """Bring the schema to the newest Alembic revision, one process at a time: an API and a worker started
    together on an empty PostgreSQL database both found no ``alembic_version`` and both created it (the second
    failed its start-up). On PostgreSQL a transaction-scoped advisory lock serialises them; the second then finds
    the schema at head. On SQLite the transaction takes the write lock first (``BEGIN IMMEDIATE``): the second
    process waits for it (the busy timeout) instead of failing on a table the first just created."""
    from alembic import command
    from alembic.config import Config

    config = Config()
    config.set_main_option("script_location", str(MIGRATIONS))
    with engine.begin() as connection:
        if engine.dialect.name == "postgresql":
            connection.execute(text(f"SET LOCAL lock_timeout = '{int(MIGRATION_WAIT_S * 1000)}ms'"))
            connection.execute(text("SELECT pg_advisory_xact_lock(:key)"), {"key": MIGRATION_LOCK_KEY})
        elif engine.dialect.name == "sqlite":
            connection.exec_driver_sql("BEGIN IMMEDIATE")
        config.attributes["connection"] = connection
        command.upgrade(config, "head")
