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
