"""One live server shared by every test that needs a server with ordinary settings (its start costs seconds,
more on a loaded machine); tests that need other settings, a kill or a full queue start their own."""

from __future__ import annotations

import os

import pytest
from fastapi.testclient import TestClient

from app.api.deps import get_interactive, get_token, wake_dispatcher
from app.core.config import Settings
from app.main import create_app
from benchmarks.local_server import TOKEN, Server

LIVE_MAX_BODY = 400_000  # small enough that the body-limit tests stay cheap


@pytest.fixture(scope="session")
def live(tmp_path_factory):
    """``subcal serve`` on loopback (one solver process, 400 kB bodies, a 2 s header deadline); at the end,
    no request it served may have left a traceback in its log."""
    server = Server(
        tmp_path_factory.mktemp("live"),
        SUBCAL_WORKERS="1",
        SUBCAL_MAX_BODY_BYTES=str(LIVE_MAX_BODY),
        SUBCAL_HEADER_TIMEOUT_S="2",
    )
    with server:
        yield server
    text = (server.data_dir / f"server-{server.port}.log").read_text()
    assert "Traceback" not in text and '"unhandled error"' not in text, "a request left a traceback"


@pytest.fixture(scope="session")
def live_actuator(live) -> int:
    """A paper-preset actuator on the live server."""
    with live.client() as c:
        return c.post("/v1/actuators", json={"name": "live", "geometry": "paper"}).json()["id"]


DATABASES = ["sqlite"] + (["postgresql"] if os.environ.get("SUBCAL_TEST_DATABASE_URL") else [])


@pytest.fixture(scope="session", params=DATABASES)
def two_servers(request, tmp_path_factory):
    """Two API processes on one database (one SQLite file; PostgreSQL when ``SUBCAL_TEST_DATABASE_URL`` is set),
    no workers: for races between processes."""
    data = tmp_path_factory.mktemp(f"two-{request.param}")
    url = os.environ["SUBCAL_TEST_DATABASE_URL"] if request.param == "postgresql" else f"sqlite:///{data / 'one.db'}"
    servers = [Server(data, url, SUBCAL_RUN_WORKERS="false", SUBCAL_WORKERS="1") for _ in range(2)]
    try:
        for server in servers:
            server.start()
        yield servers
    finally:
        for server in servers:
            server.kill_if_stuck()


class RecordingPool:
    """Stands in for the interactive pool: runs the work in-process and records what would run off the request
    thread (``calls``: the functions' names)."""

    def __init__(self):
        self.calls = []

    async def run(self, fn, *args, timeout_s=120.0, lane="heavy"):
        self.calls.append(fn.__name__)
        return fn(*args)


@pytest.fixture
def client(tmp_path):
    """The app in-process (FastAPI's TestClient): no server, no job workers, the interactive pool recorded
    (``client.pool``); modules that need another app define their own ``client``."""
    app = create_app(Settings(data_dir=tmp_path, run_workers=False, api_token="unused-real-token"))
    app.dependency_overrides[get_token] = lambda: TOKEN
    app.dependency_overrides[wake_dispatcher] = lambda: lambda: None
    pool = RecordingPool()
    app.dependency_overrides[get_interactive] = lambda: pool
    with TestClient(app, headers={"Authorization": f"Bearer {TOKEN}"}) as c:
        c.pool = pool
        yield c
