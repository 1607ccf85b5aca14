"""One live server shared by every test that needs a server with ordinary settings (its start costs seconds,
more on a loaded machine); tests that need other settings, a kill or a full queue start their own."""

from __future__ import annotations

import pytest

from benchmarks.local_server import Server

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
