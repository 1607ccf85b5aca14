"""The solver processes start in the background (app/jobs/dispatcher.py): the service answers ``/health`` while
they import the estimator, says ``solvers: starting`` until they are up and ``ready`` after. On the main of
2026-12-24 the app's start-up waited for them (~23 s on a loaded machine) before it answered anything."""

from __future__ import annotations

import threading
from typing import ClassVar

from fastapi.testclient import TestClient

from app.core.config import Settings
from app.jobs.dispatcher import Dispatcher
from app.main import create_app


class IdlePool:
    """Stands in for the solver processes' pool (nothing is queued in this test)."""

    _processes: ClassVar[dict] = {}

    def shutdown(self, wait: bool = True, cancel_futures: bool = False) -> None:
        pass


def test_health_answers_while_the_solver_processes_start_and_says_when_they_are_ready(tmp_path, monkeypatch):
    imported = threading.Event()

    def slow_pool(self):
        assert imported.wait(30), "the test released the pool"
        return IdlePool()

    monkeypatch.setattr(Dispatcher, "_new_pool", slow_pool)
    app = create_app(Settings(data_dir=tmp_path, run_workers=True, api_token="x" * 32))
    with TestClient(app) as client:  # start-up returns although the pool is still "importing"
        first = client.get("/health").json()
        assert first["status"] == "ok" and first["solvers"] == "starting"
        imported.set()
        assert app.state.dispatcher.ready.wait(10)
        assert client.get("/health").json()["solvers"] == "ready"
    assert not app.state.dispatcher.ready.is_set()  # stopped with the app


def test_a_service_without_embedded_workers_says_so(tmp_path):
    app = create_app(Settings(data_dir=tmp_path, run_workers=False, api_token="x" * 32))
    with TestClient(app) as client:
        assert client.get("/health").json()["solvers"] == "none"
