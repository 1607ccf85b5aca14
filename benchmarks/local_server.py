"""A real subcal server (uvicorn subprocess on a free loopback port), for end-to-end tests and benchmarks."""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx

TOKEN = "test-token-0123456789"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Server:
    """``subcal serve`` in a subprocess; ``start``/``stop``/``kill`` keep the data directory."""

    def __init__(self, data_dir: Path, database_url: str | None = None, cwd: str | None = None, **env: str):
        self.data_dir = data_dir
        self.cwd = cwd  # another checkout to serve from (benchmarks: before and after)
        self.database_url = database_url
        self.extra_env = env
        self.port = free_port()
        self.process: subprocess.Popen | None = None

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def client(self, token: str | None = TOKEN) -> httpx.Client:
        headers = {"Authorization": f"Bearer {token}"} if token else {}
        return httpx.Client(base_url=self.url, headers=headers, timeout=60)

    def start(self, timeout: float = 240.0, solvers: bool = True) -> Server:
        """Start the server and wait until ``/health`` answers (with ``solvers``, until it also says its solver
        processes are ready: a started server calibrates at once); a server that does not come up is killed
        (never left running to load the machine) and the error names its log."""
        env = {
            **os.environ,
            "SUBCAL_DATA_DIR": str(self.data_dir),
            "SUBCAL_API_TOKEN": TOKEN,
            "SUBCAL_WORKERS": "2",
            "OPENBLAS_NUM_THREADS": "1",
            **self.extra_env,
        }
        if self.database_url:
            env["SUBCAL_DATABASE_URL"] = self.database_url
        self.log = open(self.data_dir / f"server-{self.port}.log", "a")  # noqa: SIM115
        self.process = subprocess.Popen(
            [sys.executable, "-m", "app", "serve", "--host", "127.0.0.1", "--port", str(self.port)],
            env=env,
            cwd=self.cwd,
            stdout=self.log,
            stderr=subprocess.STDOUT,
        )
        try:
            self._wait_healthy(timeout, solvers)
        except BaseException:
            self.kill()
            raise
        return self

    def _wait_healthy(self, timeout: float, solvers: bool = True) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.process.poll() is not None:
                raise RuntimeError(f"server exited with {self.process.returncode}; see {self.log.name}")
            try:
                answer = httpx.get(self.url + "/health", timeout=1)
                if answer.status_code == 200 and not (solvers and answer.json().get("solvers") == "starting"):
                    return
            except httpx.HTTPError:
                pass
            time.sleep(0.2)
        raise RuntimeError(f"server did not become healthy within {timeout:.0f} s; see {self.log.name}")

    def __enter__(self) -> Server:
        return self.start()

    def __exit__(self, *_exc) -> None:
        self.kill_if_stuck()

    def kill_if_stuck(self) -> None:
        """Stop the server; SIGKILL it and its solver processes if it does not stop."""
        try:
            self.stop()
        finally:
            self.kill()

    def stop(self) -> None:
        if self.process and self.process.poll() is None:
            self.process.send_signal(signal.SIGINT)
            try:
                self.process.wait(timeout=20)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        self.process = None

    def kill(self) -> None:
        """SIGKILL the server and its solver processes (as a crash would)."""
        if self.process:
            children = _children(self.process.pid)
            self.process.kill()
            self.process.wait()
            for pid in children:
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pid, signal.SIGKILL)
        self.process = None


def _children(pid: int) -> list[int]:
    out = subprocess.run(["ps", "-o", "pid=", "--ppid", str(pid)], capture_output=True, text=True).stdout
    pids = [int(p) for p in out.split()]
    for child in list(pids):
        pids += _children(child)
    return pids


def wait_for_job(client: httpx.Client, url: str, timeout: float = 120.0) -> dict:
    """Poll a calibration until it is succeeded or failed."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        doc = client.get(url).json()
        if doc["status"] in ("succeeded", "failed"):
            return doc
        time.sleep(0.1)
    raise TimeoutError(f"{url} still {doc['status']}")
