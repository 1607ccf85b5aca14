"""A PostgreSQL database that is not UTF-8 (SQL_ASCII stores bytes unchecked) is refused at start-up with one
clear line, by the service and the worker alike, instead of a traceback or a server that mangles names."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest
from sqlalchemy import create_engine, text
from sqlalchemy.engine import make_url

URL = os.environ.get("SUBCAL_TEST_DATABASE_URL")
pytestmark = pytest.mark.skipif(not URL, reason="needs PostgreSQL (SUBCAL_TEST_DATABASE_URL)")


@pytest.fixture(scope="module")
def ascii_url():
    admin = create_engine(URL, isolation_level="AUTOCOMMIT")
    name = "subcal_test_sql_ascii"
    with admin.connect() as c:
        c.execute(text(f"DROP DATABASE IF EXISTS {name}"))
        c.execute(text(f"CREATE DATABASE {name} ENCODING 'SQL_ASCII' LC_COLLATE 'C' LC_CTYPE 'C' TEMPLATE template0"))
    yield make_url(URL).set(database=name).render_as_string(hide_password=False)
    with admin.connect() as c:
        c.execute(text(f"DROP DATABASE IF EXISTS {name}"))
    admin.dispose()


@pytest.mark.parametrize("command", [["serve", "--port", "1"], ["worker"]])
def test_a_sql_ascii_database_is_refused_with_one_clear_line(ascii_url, tmp_path, command):
    env = {**os.environ, "SUBCAL_DATABASE_URL": ascii_url, "SUBCAL_DATA_DIR": str(tmp_path), "SUBCAL_API_TOKEN": "t"}
    p = subprocess.run([sys.executable, "-m", "app", *command], env=env, capture_output=True, text=True, timeout=120)
    assert p.returncode == 2, (p.returncode, p.stderr[-2000:])
    assert "SQL_ASCII" in p.stderr and "createdb -E UTF8" in p.stderr
    assert "Traceback" not in p.stderr
