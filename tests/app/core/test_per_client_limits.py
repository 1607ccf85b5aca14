"""What one client cannot do to a live server (SECURITY.md, per-client limits): stall the event loop with a
hostile ``Cookie`` header, use up the connections with idle sockets, or hold a request open by trickling its
body. Each case failed on the main of 2026-12-18 (3-56 s stalls, 503s, a body never timed out)."""

from __future__ import annotations

import concurrent.futures
import contextlib
import socket
import time

import httpx
import pytest

from app.core.security import session_cookie
from benchmarks.local_server import TOKEN, Server

# a quoted value of 30,000 escaped quotes (60 kB): http.cookies.SimpleCookie takes ~6 s on it (quadratic)
HOSTILE_COOKIE = b'a="' + b'\\"' * 30_000 + b'"'


@pytest.fixture(scope="module")
def srv(tmp_path_factory):
    server = Server(
        tmp_path_factory.mktemp("per-client"),
        SUBCAL_WORKERS="1",
        SUBCAL_BODY_TIMEOUT_S="2",
        SUBCAL_MAX_CONNECTIONS="400",
        SUBCAL_MAX_CONNECTIONS_PER_CLIENT="50",
    )
    with server:
        yield server


def test_the_session_cookie_is_read_in_linear_time_whatever_else_the_header_holds():
    t0 = time.perf_counter()
    assert session_cookie(HOSTILE_COOKIE) is None
    assert session_cookie(HOSTILE_COOKIE + b"; subcal_session=ab.1.cd") == "ab.1.cd"
    assert session_cookie(b"x=1;subcal_session=v; y=2") == "v"
    assert session_cookie(b"subcal_sessionx=v") is None
    # 64 KiB parsed twice: ~0.1 ms each; the quadratic parser took 3-10 s on half of it
    assert time.perf_counter() - t0 < 0.5


def _timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t0


def test_a_hostile_cookie_is_refused_at_once_and_health_answers_meanwhile(srv):
    def hostile():
        with httpx.Client(base_url=srv.url, timeout=60) as c:
            return c.get("/v1/actuators", headers={"cookie": HOSTILE_COOKIE.decode()}).status_code

    with concurrent.futures.ThreadPoolExecutor(4) as pool:
        attacks = [pool.submit(_timed, hostile) for _ in range(3)]
        health = [_timed(lambda: httpx.get(srv.url + "/health", timeout=60).status_code) for _ in range(5)]
        answers = [f.result() for f in attacks]
    # each answer 401 (or 431 when the header block is over h11's limit), each well under a second: the
    # quadratic parse took 40-56 s on 60 kB alone
    assert all(code in (401, 431) and seconds < 2.0 for code, seconds in answers), answers
    assert all(code == 200 and seconds < 2.0 for code, seconds in health), health


def test_idle_connections_of_one_client_cannot_exhaust_the_server(srv):
    idle: list[socket.socket] = []
    try:
        for _ in range(1000):  # 2.5x the global cap of 400, all from this one address
            s = socket.create_connection(("127.0.0.1", srv.port), timeout=5)
            idle.append(s)
        time.sleep(0.5)
        with srv.client() as c:
            assert c.get("/v1/presets").status_code == 200
        assert httpx.get(srv.url + "/health", timeout=10).status_code == 200
        open_ones = 0
        for s in idle:
            s.setblocking(False)
            try:
                if s.recv(1) == b"":
                    continue  # closed by the server: an evicted idle connection
            except BlockingIOError:
                pass  # open, nothing said
            except ConnectionResetError:
                continue
            open_ones += 1
        assert open_ones <= 50, f"{open_ones} idle connections of one client kept open (cap 50)"
    finally:
        for s in idle:
            s.close()
    with httpx.Client(base_url=srv.url, headers={"Authorization": f"Bearer {TOKEN}"}) as c:
        assert c.get("/v1/presets").status_code == 200


def test_a_body_that_trickles_in_is_timed_out(srv):
    with socket.create_connection(("127.0.0.1", srv.port), timeout=10) as s:
        s.sendall(
            b"POST /v1/actuators HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer " + TOKEN.encode() + b"\r\n"
            b"Content-Type: application/json\r\nContent-Length: 100\r\n\r\n{"
        )
        t0 = time.monotonic()
        answer = b""
        for _ in range(20):  # one byte every 0.5 s would take 50 s; the body is due within 2 s
            try:
                s.sendall(b" ")
            except OSError:
                break
            s.settimeout(0.5)
            with contextlib.suppress(TimeoutError):
                chunk = s.recv(4096)
                answer += chunk
                if not chunk or b"\r\n\r\n" in answer:
                    break
        assert answer.startswith(b"HTTP/1.1 408"), answer[:200]
        assert time.monotonic() - t0 < 10  # 2.0 s quiet (the 2 s body deadline): 5x
