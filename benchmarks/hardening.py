"""``subcal bench hardening``: the probes of hardening round 3 against a live server (BENCHMARKS.md).

Starts a real server on loopback (``--server-tree DIR`` runs the server from another checkout, e.g. the
previous release, so that before and after are measured by the same probe) and measures:

1. memory: the server's resident memory while eight clients without a token each POST 60 MiB to
   ``/v1/actuators`` at once (peak and after, growth over the idle server);
2. the interactive pool: ten parallel heavy designs (100 samples, 2,000 candidates, validation criterion):
   the status codes; then the pool's process SIGKILLed (as the OOM killer would) and the status of the
   next design;
3. lists with large sessions stored (three of 20,000 samples, two of them calibrated, and one of 100,000):
   median latency of the session list, the calibration history, the actuator page and a drift request
   that answers 404.
"""

from __future__ import annotations

import argparse
import os
import signal
import statistics
import subprocess
import tempfile
import threading
import time
from pathlib import Path

import httpx

from benchmarks.common import emit, machine
from benchmarks.local_server import TOKEN, Server, _children, wait_for_job
from kinematics.geometry import PRESETS
from kinematics.simulate import noise_for_level, simulate_campaign

BIG_BODY = 60 * 1024 * 1024


def _rss_mib(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def unauthenticated_bodies(server: Server, clients: int = 8) -> dict:
    """Peak and final growth of the server's RSS (MiB) under ``clients`` parallel 60 MiB POSTs without a token."""
    pid = server.process.pid
    idle = _rss_mib(pid)
    peak = [idle]
    stop = threading.Event()

    def sample() -> None:
        while not stop.is_set():
            peak[0] = max(peak[0], _rss_mib(pid))
            time.sleep(0.02)

    statuses: list[str] = []

    def post() -> None:
        try:
            r = httpx.post(server.url + "/v1/actuators", content=b"[" + b"1," * (BIG_BODY // 2 - 1) + b"1]", timeout=60)
            statuses.append(str(r.status_code))
        except httpx.HTTPError as exc:  # the server may close before the body is sent
            statuses.append(type(exc).__name__)

    sampler = threading.Thread(target=sample)
    sampler.start()
    t0 = time.perf_counter()
    threads = [threading.Thread(target=post) for _ in range(clients)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    seconds = time.perf_counter() - t0
    time.sleep(1.0)
    stop.set()
    sampler.join()
    return {
        "idle_mib": idle,
        "peak_growth_mib": peak[0] - idle,
        "growth_after_mib": _rss_mib(pid) - idle,
        "seconds": seconds,
        "answers": sorted(statuses),
    }


def pool(server: Server, c: httpx.Client, actuator: int) -> dict:
    """Statuses of ten parallel heavy designs, then of a design after the pool's process was SIGKILLed."""
    before = set(_children(server.process.pid))
    c.post(f"/v1/actuators/{actuator}/designs", json={"samples": 10})  # starts the interactive pool
    heavy = {"samples": 100, "candidates": 2000, "criterion": "validation"}  # the largest design admitted
    statuses: list[int] = []

    def design() -> None:
        with server.client() as own:
            statuses.append(_status(own, f"/v1/actuators/{actuator}/designs", heavy))

    threads = [threading.Thread(target=design) for _ in range(10)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for pid in set(_children(server.process.pid)) - before:
        cmdline = Path(f"/proc/{pid}/cmdline").read_bytes() if Path(f"/proc/{pid}").exists() else b""
        if b"spawn_main" in cmdline:
            os.kill(pid, signal.SIGKILL)
    time.sleep(0.5)
    after_kill = [_status(c, f"/v1/actuators/{actuator}/designs", {"samples": 10}) for _ in range(2)]
    return {"parallel_heavy_designs": sorted(statuses, key=str), "after_sigkill": after_kill}


def _status(c: httpx.Client, url: str, body: dict) -> int | str:
    """The status code of a POST, or the name of the transport error."""
    try:
        return c.post(url, json=body, timeout=180).status_code
    except httpx.HTTPError as exc:
        return type(exc).__name__


def _median_ms(fn, n: int = 5) -> float:
    fn()  # warm-up
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(times)


def lists(server: Server, c: httpx.Client) -> dict:
    """Median latencies (ms) of the lists with large sessions stored (module docstring)."""
    p = PRESETS["paper"]
    actuator = c.post("/v1/actuators", json={"name": "large", "geometry": "paper"}).json()["id"]
    jobs = []
    for k, n in enumerate((20_000, 20_000, 20_000, 100_000)):
        doc = simulate_campaign(p.geometry, p.workspace, noise_for_level("mid"), n_samples=n, seed=40 + k).session
        sid = c.post(f"/v1/actuators/{actuator}/sessions", json=doc.to_dict(), timeout=300).json()["id"]
        if k < 2:
            jobs.append(c.post(f"/v1/sessions/{sid}/calibrations").json()["url"])
    for url in jobs:
        wait_for_job(c, url, timeout=600)
    with httpx.Client(base_url=server.url, timeout=60) as browser:
        browser.post("/login", data={"token": TOKEN})
        page = _median_ms(lambda: browser.get(f"/ui/actuators/{actuator}"))
    return {
        "sessions_list_ms": _median_ms(lambda: c.get(f"/v1/actuators/{actuator}/sessions")),
        "history_ms": _median_ms(lambda: c.get(f"/v1/actuators/{actuator}/calibrations")),
        "actuator_page_ms": page,
        "drift_404_ms": _median_ms(lambda: c.get(f"/v1/actuators/{actuator}/drift", params={"to_id": 999_999})),
    }


def run(tree: str | None) -> dict:
    """All three probes on one server (started from ``tree`` when given)."""
    env = {"PYTHONPATH": tree} if tree else {}
    with tempfile.TemporaryDirectory() as tmp:
        server = Server(Path(tmp), cwd=tree, SUBCAL_WORKERS="2", **env).start()
        try:
            with server.client() as c:
                actuator = c.post("/v1/actuators", json={"name": "probe", "geometry": "paper"}).json()["id"]
                out = {"memory": unauthenticated_bodies(server), "pool": pool(server, c, actuator)}
                out["lists"] = lists(server, c)
            revision = subprocess.run(
                ["git", "-C", tree or ".", "rev-parse", "--short", "HEAD"], capture_output=True, text=True
            ).stdout.strip()
            return {"machine": machine(), "server_tree": tree or ".", "revision": revision, **out}
        finally:
            server.stop()


def markdown(r: dict) -> str:
    """One run's figures as a Markdown list (the BENCHMARKS.md note puts two runs side by side)."""
    m, p, lst = r["memory"], r["pool"], r["lists"]
    return "\n".join(
        [
            f"- server {r['revision']} on {r['machine']}",
            f"- eight unauthenticated 60 MiB POSTs: RSS +{m['peak_growth_mib']:.0f} MiB at peak, "
            f"+{m['growth_after_mib']:.0f} MiB after ({m['seconds']:.2f} s; answers {m['answers']})",
            f"- ten parallel heavy designs: {p['parallel_heavy_designs']}; after SIGKILL of the pool: {p['after_sigkill']}",
            f"- with 3 x 20,000 + 100,000 samples stored: sessions list {lst['sessions_list_ms']:.0f} ms, history "
            f"{lst['history_ms']:.0f} ms, actuator page {lst['actuator_page_ms']:.0f} ms, drift 404 "
            f"{lst['drift_404_ms']:.0f} ms",
        ]
    )


def main(args: argparse.Namespace) -> int:
    """Run, print, and write JSON when asked (the note in BENCHMARKS.md is written by hand from two runs)."""
    r = run(getattr(args, "server_tree", None))
    args.markdown = None  # the section compares two runs: written by hand, not replaced
    return emit(args, "hardening", r, markdown(r))
