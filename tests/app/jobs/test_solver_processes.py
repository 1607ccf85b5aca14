"""The dispatcher's solver processes do not outlive a killed server."""

from __future__ import annotations

import signal
import time

from benchmarks.local_server import Server, _children
from kinematics.geometry import PRESETS

PAPER = PRESETS["paper"]


def test_solver_processes_exit_when_the_server_is_killed(tmp_path):
    server = Server(tmp_path, SUBCAL_WORKERS="2").start()
    try:
        children = _children(server.process.pid)
        assert len(children) >= 2
    finally:  # the kill is the test; a failed assertion must not leave the server running
        server.process.send_signal(signal.SIGKILL)
        server.process.wait()
        server.process = None
    deadline = time.monotonic() + 15
    alive = children
    while time.monotonic() < deadline and alive:
        alive = [p for p in children if _alive(p)]
        time.sleep(0.2)
    assert alive == [], "solver processes outlived the server"


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().split()[2] != "Z"
    except FileNotFoundError:
        return False
