"""``subcal bench service``: job overhead, concurrent clients, GET throughput (loopback only).

Starts a real server (uvicorn subprocess, SQLite in a temporary directory, on
127.0.0.1) and measures from outside, with bounded request counts and times.
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import threading
import time
from datetime import datetime
from pathlib import Path

import httpx

from benchmarks.common import machine, update_markdown_section
from benchmarks.local_server import Server, wait_for_job
from kinematics.geometry import PRESETS
from kinematics.simulate import noise_for_level, simulate_campaign


def _session_doc(seed: int) -> dict:
    p = PRESETS["paper"]
    return simulate_campaign(p.geometry, p.workspace, noise_for_level("mid"), n_samples=50, seed=seed).session.to_dict()


def _seconds(a: str, b: str) -> float:
    return (datetime.fromisoformat(b) - datetime.fromisoformat(a)).total_seconds()


def job_overhead(c: httpx.Client, session_id: int, n: int) -> dict:
    """Sequential jobs: server-side created->finished minus the solve, and client-side round trip."""
    server_overhead, client_total, solve = [], [], []
    for _ in range(n):
        t0 = time.perf_counter()
        url = c.post(f"/v1/sessions/{session_id}/calibrations").json()["url"]
        while (doc := c.get(url).json())["status"] not in ("succeeded", "failed"):
            time.sleep(0.002)
        client_total.append(time.perf_counter() - t0)
        solve.append(doc["solve_seconds"])
        server_overhead.append(_seconds(doc["created_at"], doc["finished_at"]) - doc["solve_seconds"])
    return {
        "jobs": n,
        "median_overhead_s": statistics.median(server_overhead),
        "max_overhead_s": max(server_overhead),
        "median_solve_s": statistics.median(solve),
        "median_client_round_trip_s": statistics.median(client_total),
    }


def concurrent_clients(server: Server, actuator: int, n_clients: int, doc: dict) -> dict:
    """Each client uploads a 50-sample session, calibrates and polls to the end."""
    outcomes: list[str] = []
    errors: list[str] = []
    lock = threading.Lock()

    def client() -> None:
        try:
            with server.client() as c:
                sid = c.post(f"/v1/actuators/{actuator}/sessions", json=doc).raise_for_status().json()["id"]
                url = c.post(f"/v1/sessions/{sid}/calibrations").raise_for_status().json()["url"]
                job = wait_for_job(c, url, timeout=300)
            with lock:
                outcomes.append(job["status"])
        except Exception as exc:
            with lock:
                errors.append(f"{type(exc).__name__}: {exc}")

    t0 = time.perf_counter()
    threads = [threading.Thread(target=client) for _ in range(n_clients)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    return {
        "clients": n_clients,
        "seconds": time.perf_counter() - t0,
        "succeeded": outcomes.count("succeeded"),
        "failed": outcomes.count("failed"),
        "errors": errors,
    }


def get_throughput(server: Server, paths: list[str], n_threads: int = 4, seconds: float = 5.0) -> dict:
    """GET requests per second over ``seconds`` with ``n_threads`` keep-alive clients."""
    counts, statuses = [0] * n_threads, []
    latencies: list[float] = []
    stop = time.perf_counter() + seconds
    lock = threading.Lock()

    def worker(k: int) -> None:
        local = []
        with server.client() as c:
            i = 0
            while time.perf_counter() < stop:
                t0 = time.perf_counter()
                r = c.get(paths[i % len(paths)])
                local.append(time.perf_counter() - t0)
                if r.status_code != 200:
                    statuses.append(r.status_code)
                counts[k] += 1
                i += 1
        with lock:
            latencies.extend(local)

    threads = [threading.Thread(target=worker, args=(k,)) for k in range(n_threads)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    latencies.sort()
    return {
        "threads": n_threads,
        "seconds": seconds,
        "requests": sum(counts),
        "requests_per_s": sum(counts) / seconds,
        "non_200": len(statuses),
        "p50_ms": 1e3 * latencies[len(latencies) // 2],
        "p95_ms": 1e3 * latencies[int(len(latencies) * 0.95)],
    }


def run(quick: bool = False) -> dict:
    """All three measurements against one fresh server."""
    with tempfile.TemporaryDirectory() as tmp:
        server = Server(Path(tmp), SUBCAL_WORKERS="2", SUBCAL_LOG_LEVEL="WARNING").start()
        try:
            with server.client() as c:
                actuator = c.post("/v1/actuators", json={"name": "bench", "geometry": "paper"}).json()["id"]
                doc = _session_doc(1)
                sid = c.post(f"/v1/actuators/{actuator}/sessions", json=doc).json()["id"]
                overhead = job_overhead(c, sid, 5 if quick else 30)
                job_id = c.get(f"/v1/actuators/{actuator}/calibrations").json()[0]["id"]
            concurrent = concurrent_clients(server, actuator, 5 if quick else 20, doc)
            paths = [f"/v1/actuators/{actuator}", f"/v1/sessions/{sid}", f"/v1/calibrations/{job_id}", "/v1/presets"]
            throughput = get_throughput(server, paths, seconds=2.0 if quick else 8.0)
        finally:
            server.stop()
    return {"machine": machine(), "job_overhead": overhead, "concurrent": concurrent, "get": throughput}


def markdown(r: dict) -> str:
    """The BENCHMARKS.md section."""
    o, c, g = r["job_overhead"], r["concurrent"], r["get"]
    return f"""## Service (`subcal bench service`)

Machine: {r["machine"]}; one uvicorn server with 2 solver processes, SQLite (WAL), clients on
the same 2 cores over loopback.

| measurement | figure | target |
|---|---:|---:|
| job overhead beyond the solve (median of {o["jobs"]} sequential 50-sample jobs, server timestamps) | {o["median_overhead_s"] * 1e3:.1f} ms (max {o["max_overhead_s"] * 1e3:.1f} ms) | <= 50 ms |
| solve itself (median, in the worker process) | {o["median_solve_s"] * 1e3:.1f} ms | |
| client round trip: POST, poll every 2 ms until succeeded (median) | {o["median_client_round_trip_s"] * 1e3:.1f} ms | |
| {c["clients"]} concurrent clients, each upload + calibrate + poll | {c["succeeded"]} succeeded, {c["failed"]} failed, {len(c["errors"])} errors in {c["seconds"]:.1f} s | no error, no lost job |
| GET throughput ({g["threads"]} keep-alive clients, {g["seconds"]:.0f} s, mixed resources) | {g["requests_per_s"]:.0f} req/s, p50 {g["p50_ms"]:.1f} ms, p95 {g["p95_ms"]:.1f} ms, non-200: {g["non_200"]} | >= 200 req/s |
"""


def main(args: argparse.Namespace) -> int:
    """Run, print, and write JSON / the Markdown section when asked."""
    r = run(quick=args.quick)
    print(markdown(r))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(r, fh, indent=1)
    if args.markdown:
        update_markdown_section(args.markdown, "service", markdown(r))
    return 0
