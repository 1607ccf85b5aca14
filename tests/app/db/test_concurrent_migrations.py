"""Two processes migrating one empty database at once (app/db/session.py ``upgrade_schema``): an API and a worker
started together by compose, or two servers on one new SQLite file. Before the locks both created
``alembic_version`` and one failed its start-up (2 of 2 tries on PostgreSQL, 3 of 3 on SQLite here; on SQLite
also switching the new file to WAL at connect, 1 in 5); now both start, the second finding the schema at head."""

from __future__ import annotations

import os
import subprocess
import sys
import time

import pytest
import sqlalchemy as sa

URL = os.environ.get("SUBCAL_TEST_DATABASE_URL")
RACE_DB = "subcal_migration_race"


def _race(url: str) -> None:
    """Both processes connect and import first, then migrate at the same moment; both must succeed, once."""
    start = time.time() + 3.0
    code = (
        "import time\nfrom app.db.session import make_engine, upgrade_schema\n"
        f"e = make_engine({url!r})\nwith e.connect(): pass\ntime.sleep(max(0, {start!r} - time.time()))\n"
        "upgrade_schema(e)\n"
    )
    runs = [subprocess.Popen([sys.executable, "-c", code], stderr=subprocess.PIPE, text=True) for _ in range(2)]
    outcomes = [(p.wait(timeout=120), p.stderr.read()) for p in runs]
    assert [rc for rc, _ in outcomes] == [0, 0], [err[-500:] for _, err in outcomes]
    engine = sa.create_engine(url)
    try:
        with engine.connect() as c:
            assert c.execute(sa.text("SELECT count(*) FROM alembic_version")).scalar() == 1
    finally:
        engine.dispose()


def test_two_processes_migrating_a_new_sqlite_file_at_once_both_start(tmp_path):
    _race(f"sqlite:///{tmp_path / 'subcal.db'}")


@pytest.mark.skipif(URL is None, reason="needs PostgreSQL (SUBCAL_TEST_DATABASE_URL)")
def test_two_processes_migrating_an_empty_postgresql_database_at_once_both_start():
    admin = sa.create_engine(URL, isolation_level="AUTOCOMMIT")
    with admin.connect() as c:
        c.execute(sa.text(f"DROP DATABASE IF EXISTS {RACE_DB}"))
        c.execute(sa.text(f"CREATE DATABASE {RACE_DB}"))
    try:
        _race(sa.engine.make_url(URL).set(database=RACE_DB).render_as_string(hide_password=False))
    finally:
        with admin.connect() as c:
            c.execute(sa.text(f"DROP DATABASE IF EXISTS {RACE_DB} WITH (FORCE)"))
        admin.dispose()
