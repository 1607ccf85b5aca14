"""Connections that never finish their request headers are closed by the header deadline."""

from __future__ import annotations

import socket
import time

import httpx

from kinematics.geometry import PRESETS

PAPER = PRESETS["paper"]


def test_connections_that_never_finish_their_headers_are_closed(live):
    socks = []
    for _ in range(300):
        s = socket.create_connection(("127.0.0.1", live.port))
        s.sendall(b"GET /health HTTP/1.1\r\nHost: x\r\n")  # and never the blank line
        socks.append(s)
    t0 = time.perf_counter()
    assert httpx.get(live.url + "/health", timeout=5).status_code == 200  # serving meanwhile
    deadline = time.monotonic() + 10
    closed = 0
    for s in socks:
        s.settimeout(max(deadline - time.monotonic(), 0.1))
        try:
            closed += s.recv(1) == b""
        except ConnectionResetError:
            closed += 1  # closed with its half-read headers unread: evicted by the per-client cap (reset)
        except (TimeoutError, OSError):
            pass
        s.close()
    # the header deadline (2 s here) closed every one, or the per-client cap evicted it first (they stayed open)
    assert closed == 300, closed
    assert time.perf_counter() - t0 < 12
