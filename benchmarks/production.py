"""``subcal bench production``: what one client can do to a live server (BENCHMARKS.md "production").

Starts a real server on loopback (``--server-tree DIR`` runs it from another checkout, so that before and
after are measured by the same probe) and measures:

1. a hostile ``Cookie`` header: three clients at once send a 60 kB quoted value of escaped quotes without a
   token; each answer's status and seconds, and ``/health``'s latency meanwhile;
2. idle connections: one client opens 1,000 TCP connections and sends nothing (the server's global cap set
   to 400); then the status of an authenticated request and of ``/health`` on new connections, and how many
   of the idle ones the server still holds open;
3. what grows with what was stored (item 8): :mod:`benchmarks.big_documents`.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import socket
import subprocess
import tempfile
import time
from pathlib import Path

import httpx

from benchmarks.big_documents import markdown as big_markdown
from benchmarks.big_documents import run_probes as big_probes
from benchmarks.common import emit, machine
from benchmarks.local_server import Server

HOSTILE_COOKIE = 'a="' + '\\"' * 30_000 + '"'  # 60 kB: http.cookies takes ~6 s on it alone
IDLE = 1000
CAP = 400


def _timed(fn) -> tuple[object, float]:
    t0 = time.perf_counter()
    try:
        out = fn()
    except httpx.HTTPError as exc:
        out = type(exc).__name__
    return out, time.perf_counter() - t0


def hostile_cookie(server: Server) -> dict:
    """Three hostile-cookie requests at once and five /health calls meanwhile: statuses and seconds."""

    def attack():
        with httpx.Client(base_url=server.url, timeout=120) as c:
            return c.get("/v1/actuators", headers={"cookie": HOSTILE_COOKIE}).status_code

    def health():
        return httpx.get(server.url + "/health", timeout=120).status_code

    with concurrent.futures.ThreadPoolExecutor(4) as ex:
        attacks = [ex.submit(_timed, attack) for _ in range(3)]
        time.sleep(0.05)
        healths = [_timed(health) for _ in range(5)]
        answers = [f.result() for f in attacks]
    return {
        "answers": [a for a, _ in answers],
        "answer_seconds": [round(s, 3) for _, s in answers],
        "health": [h for h, _ in healths],
        "health_seconds_max": round(max(s for _, s in healths), 3),
    }


def idle_flood(server: Server) -> dict:
    """1,000 idle connections from one address, then new requests: their statuses, and the idle ones kept."""
    idle: list[socket.socket] = []
    try:
        for _ in range(IDLE):
            idle.append(socket.create_connection(("127.0.0.1", server.port), timeout=5))
        time.sleep(0.5)
        with server.client() as c:
            authenticated = [_timed(lambda c=c: c.get("/v1/presets").status_code) for _ in range(3)]
        health = [_timed(lambda: httpx.get(server.url + "/health", timeout=30).status_code) for _ in range(3)]
        kept = 0
        for s in idle:
            s.setblocking(False)
            try:
                kept += s.recv(1) != b""
            except BlockingIOError:
                kept += 1
            except OSError:
                pass
    finally:
        for s in idle:
            s.close()
    return {
        "authenticated": [a for a, _ in authenticated],
        "health": [h for h, _ in health],
        "idle_kept_open": kept,
    }


def run(tree: str | None) -> dict:
    """Both probes, each on a fresh server (started from ``tree`` when given)."""
    env = {"PYTHONPATH": tree} if tree else {}
    out: dict = {}
    for name, probe, extra in (
        ("hostile_cookie", hostile_cookie, {}),
        ("idle_flood", idle_flood, {"SUBCAL_MAX_CONNECTIONS": str(CAP)}),
        ("big_documents", big_probes, {}),
    ):
        with tempfile.TemporaryDirectory() as tmp:
            server = Server(Path(tmp), cwd=tree, SUBCAL_WORKERS="1", **env, **extra)
            try:
                server.start()
                out[name] = probe(server)
            finally:
                server.kill_if_stuck()
    revision = subprocess.run(
        ["git", "-C", tree or ".", "rev-parse", "--short", "HEAD"], capture_output=True, text=True
    ).stdout.strip()
    return {"machine": machine(), "server_tree": tree or ".", "revision": revision, **out}


def markdown(r: dict) -> str:
    """One run's figures as a Markdown list (the BENCHMARKS.md section puts two runs side by side)."""
    h, f = r["hostile_cookie"], r["idle_flood"]
    return "\n".join(
        [
            f"- server {r['revision']} on {r['machine']}",
            f"- three hostile 60 kB cookies at once: answers {h['answers']} in {h['answer_seconds']} s; "
            f"/health {h['health']}, slowest {h['health_seconds_max']} s",
            f"- {IDLE} idle connections (cap {CAP}): authenticated {f['authenticated']}, /health {f['health']}, "
            f"{f['idle_kept_open']} idle kept open",
            *big_markdown(r["big_documents"]),
        ]
    )


def main(args: argparse.Namespace) -> int:
    """Run, print, and write JSON when asked (the BENCHMARKS.md section is written by hand from two runs)."""
    r = run(getattr(args, "server_tree", None))
    args.markdown = None  # the section compares two runs: written by hand, not replaced
    return emit(args, "production", r, markdown(r))
