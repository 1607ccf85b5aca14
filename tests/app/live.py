"""Helpers of the tests that talk to a live server (the ``live`` fixture of tests/app/conftest.py)."""

from __future__ import annotations

import httpx

from benchmarks.local_server import TOKEN
from kinematics.geometry import PRESETS
from kinematics.simulate import noise_for_level, simulate_campaign

PAPER = PRESETS["paper"]


def paper_session_doc(n: int = 50, seed: int = 1) -> dict:
    """A simulated paper-preset Session document of ``n`` samples (mid noise), seeded."""
    return simulate_campaign(
        PAPER.geometry, PAPER.workspace, noise_for_level("mid"), n_samples=n, seed=seed
    ).session.to_dict()


def upload(c: httpx.Client, actuator: int, body: dict, **kw) -> httpx.Response:
    """POST a session (``body`` as JSON unless ``kw`` says otherwise) to the actuator."""
    return c.post(f"/v1/actuators/{actuator}/sessions", **(kw or {"json": body}))


def login(server) -> str:
    """A browser session cookie from the login form."""
    with httpx.Client(base_url=server.url) as c:
        return c.post("/login", data={"token": TOKEN}).cookies["subcal_session"]


def race(calls) -> tuple[httpx.Response, httpx.Response]:
    """Run two calls (each ``() -> Response``) at the same moment from two threads; (winner, loser): the answer
    with the lower status first (201/202 before 409)."""
    import threading

    barrier, answers = threading.Barrier(len(calls)), [None] * len(calls)

    def run(k: int) -> None:
        barrier.wait()
        answers[k] = calls[k]()

    threads = [threading.Thread(target=run, args=(k,)) for k in range(len(calls))]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    return tuple(sorted(answers, key=lambda r: r.status_code))
