"""``subcal bench service``: job overhead, concurrent clients, GET throughput (loopback only).

Starts a real server (uvicorn subprocess, SQLite in a temporary directory, on
127.0.0.1) and measures from outside, with bounded request counts and times.
"""

from __future__ import annotations

import argparse
import itertools
import statistics
import tempfile
import threading
import time
from datetime import datetime
from pathlib import Path

import httpx

from benchmarks.common import emit, machine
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


def _variant(doc: dict, n: int) -> dict:
    """The session ``doc`` without one or two of its samples, different for each ``n`` below ``N^2``."""
    count = len(doc["samples"])
    drop = {n % count, (n // count - 1 + n) % count} if n >= count else {n % count}
    return {**doc, "samples": [s for k, s in enumerate(doc["samples"]) if k not in drop]}


def load_test(
    server: Server, actuator: int, doc: dict, clients: int = 50, seconds: float = 60.0, seed: int = 0
) -> dict:
    """Bounded mixed load: uploads, calibrations, polling, IK and reads from ``clients`` threads.

    Every request counts; afterwards every submitted job is polled to its end.
    Returns status counts (5xx must be zero), lost jobs and GET latency percentiles.
    """
    import random

    deadline = time.perf_counter() + seconds
    lock = threading.Lock()
    statuses: dict[int, int] = {}
    get_latencies: list[float] = []
    submitted: list[str] = []
    errors: list[str] = []
    poses = {"poses": [[0.0, 0.0, 564.124, 0.0, 0.0, 0.0], [5.0, -5.0, 570.0, 1.0, -1.0, 0.5]] * 5}
    uploads = itertools.count()  # each upload leaves other samples out: the same samples are stored once (409)

    def client(k: int) -> None:
        rng = random.Random(seed * 1000 + k)
        own_sessions: list[int] = []
        own_jobs: list[str] = []
        done_job: int | None = None
        local_status: dict[int, int] = {}
        local_lat: list[float] = []
        try:
            with server.client() as c:
                while time.perf_counter() < deadline:
                    x = rng.random()
                    t0 = time.perf_counter()
                    if x < 0.08 or not own_sessions:
                        r = c.post(f"/v1/actuators/{actuator}/sessions", json=_variant(doc, next(uploads)))
                        if r.status_code == 201:
                            own_sessions.append(r.json()["id"])
                    elif x < 0.16:
                        r = c.post(f"/v1/sessions/{rng.choice(own_sessions)}/calibrations")
                        if r.status_code == 202:
                            own_jobs.append(r.json()["url"])
                    elif x < 0.36 and done_job is not None:
                        r = c.post(f"/v1/calibrations/{done_job}/inverse-kinematics", json=poses)
                    else:
                        path = (
                            rng.choice(own_jobs) if own_jobs and x < 0.7 else f"/v1/sessions/{rng.choice(own_sessions)}"
                        )
                        r = c.get(path)
                        local_lat.append(time.perf_counter() - t0)
                        if path in own_jobs and r.status_code == 200 and r.json()["status"] == "succeeded":
                            done_job = r.json()["id"]
                    local_status[r.status_code] = local_status.get(r.status_code, 0) + 1
                    time.sleep(rng.uniform(0.0, 0.05))
        except Exception as exc:
            with lock:
                errors.append(f"{type(exc).__name__}: {exc}")
        with lock:
            for code, n in local_status.items():
                statuses[code] = statuses.get(code, 0) + n
            get_latencies.extend(local_lat)
            submitted.extend(own_jobs)

    threads = [threading.Thread(target=client, args=(k,)) for k in range(clients)]
    t0 = time.perf_counter()
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    elapsed = time.perf_counter() - t0
    lost, unfinished, failed = 0, 0, 0
    with server.client() as c:
        for url in submitted:
            try:
                job = wait_for_job(c, url, timeout=300)
                failed += job["status"] == "failed"
            except TimeoutError:
                unfinished += 1
            except Exception:
                lost += 1
        history = {h["id"] for h in c.get(f"/v1/actuators/{actuator}/calibrations").json()}
    lost += sum(1 for url in submitted if int(url.rsplit("/", 1)[1]) not in history)
    get_latencies.sort()
    n = len(get_latencies)
    return {
        "clients": clients,
        "seconds": elapsed,
        "requests": sum(statuses.values()),
        "statuses": {str(k): v for k, v in sorted(statuses.items())},
        "server_errors": sum(v for k, v in statuses.items() if k >= 500),
        "client_errors": errors,
        "jobs_submitted": len(submitted),
        "jobs_failed": failed,
        "jobs_unfinished": unfinished,
        "jobs_lost": lost,
        "get_p50_ms": 1e3 * get_latencies[n // 2] if n else None,
        "get_p95_ms": 1e3 * get_latencies[int(n * 0.95)] if n else None,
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
            load = load_test(server, actuator, doc, clients=10 if quick else 50, seconds=5.0 if quick else 60.0)
        finally:
            server.stop()
    return {"machine": machine(), "job_overhead": overhead, "concurrent": concurrent, "get": throughput, "load": load}


def markdown(r: dict) -> str:
    """The BENCHMARKS.md section."""
    o, c, g, ld = r["job_overhead"], r["concurrent"], r["get"], r["load"]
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
| load: {ld["clients"]} clients, {ld["seconds"]:.0f} s, uploads + calibrations + polling + IK | {ld["requests"]} requests, statuses {ld["statuses"]}, 5xx: {ld["server_errors"]} | zero 5xx |
| load: jobs | {ld["jobs_submitted"]} submitted, {ld["jobs_failed"]} failed, {ld["jobs_unfinished"]} unfinished, {ld["jobs_lost"]} lost | zero lost |
| load: GET latency under load | p50 {ld["get_p50_ms"]:.1f} ms, p95 {ld["get_p95_ms"]:.1f} ms | reported |

The load clients sleep 0-50 ms between requests; 503 answers (queue full) would be listed under statuses.
"""


def main(args: argparse.Namespace) -> int:
    """Run, print, and write JSON / the Markdown section when asked."""
    r = run(quick=args.quick)
    return emit(args, "service", r, markdown(r))
