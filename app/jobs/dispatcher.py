"""The job dispatcher: claims queued jobs and solves them in worker processes.

Solves never run on the event loop, nor in the API process at all: GTSAM and
numpy hold the GIL, so they run in a process pool. The dispatcher is a thread
(inside the API process, or alone in ``subcal worker``) that claims jobs up to
the pool size, sends heartbeats, enforces the per-job time limit (the pool is
restarted to stop a runaway solve), and stores each outcome.
"""

from __future__ import annotations

import json
import logging
import multiprocessing
import os
import socket
import threading
import time
import uuid
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass

from sqlalchemy.orm import sessionmaker

from app.core.config import Settings
from app.db import crud
from app.jobs import queue
from app.jobs.runner import init_worker, solve, warm_up

log = logging.getLogger("subcal.jobs")


@dataclass
class _Running:
    job_id: int
    future: Future
    started: float


class Dispatcher:
    """Runs queued calibration jobs with ``settings.workers`` solver processes."""

    def __init__(self, settings: Settings, factory: sessionmaker, on_finished=None):
        self.settings = settings
        self.factory = factory
        self.worker_id = f"{socket.gethostname()}:{os.getpid()}:{uuid.uuid4().hex[:8]}"
        self.wake = threading.Event()
        self._stop = threading.Event()
        self._running: dict[int, _Running] = {}
        self._pool: ProcessPoolExecutor | None = None
        self._thread: threading.Thread | None = None
        self._on_finished = on_finished  # callback(status, seconds)
        self.ready = threading.Event()  # the solver processes are up (imports paid): /health says so

    def _new_pool(self) -> ProcessPoolExecutor:
        pool = ProcessPoolExecutor(
            max_workers=self.settings.workers,
            mp_context=multiprocessing.get_context("spawn"),
            initializer=init_worker,
        )
        for f in [pool.submit(warm_up) for _ in range(self.settings.workers)]:
            f.result()
        return pool

    def start(self) -> None:
        """Start the dispatcher thread; it starts the pool first (the solver processes import the estimator, seconds
        on a loaded machine), so that the service answers ``/health`` at once and says when the solvers are
        ready. Queued jobs wait for the pool meanwhile."""
        self._thread = threading.Thread(target=self._run, name="subcal-dispatcher", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        try:
            pool = self._new_pool()
        except Exception:  # a pool that cannot start: the service keeps answering, /health says "starting"
            log.exception("the solver processes did not start")
            return
        if self._stop.is_set():  # stopped while the processes imported
            self._pool = pool
            self._kill_pool()
            return
        self._pool = pool
        self.ready.set()
        log.info("dispatcher %s ready with %d solver processes", self.worker_id, self.settings.workers)
        self._loop()

    def stop(self) -> None:
        """Stop claiming; running jobs are abandoned to the lease (re-run elsewhere or on restart)."""
        self._stop.set()
        self.wake.set()
        if self._thread:
            self._thread.join(timeout=10)
        if self._pool:
            self._kill_pool()
        self.ready.clear()

    def _kill_pool(self) -> None:
        pool, self._pool = self._pool, None
        if pool is None:
            return
        for process in list(getattr(pool, "_processes", {}).values()):
            process.terminate()
        pool.shutdown(wait=False, cancel_futures=True)

    def run_forever(self) -> None:
        """For ``subcal worker``: start and block until interrupted."""
        self.start()
        try:
            while not self._stop.is_set():
                time.sleep(0.5)
        finally:
            self.stop()

    def _loop(self) -> None:
        last_beat = last_stale = 0.0
        while not self._stop.is_set():
            try:
                self._fill()
                self._collect()
                now = time.monotonic()
                if now - last_beat > self.settings.job_lease_s / 3:
                    queue.heartbeat(self.factory, list(self._running), self.worker_id)
                    last_beat = now
                if now - last_stale > self.settings.job_lease_s / 2:
                    if queue.requeue_stale(self.factory, self.settings.job_lease_s):
                        log.warning("re-queued jobs whose worker went silent")
                    last_stale = now
            except Exception:  # the loop must survive a database hiccup
                log.exception("dispatcher iteration failed; retrying")
                time.sleep(1.0)
            self.wake.wait(timeout=0.05 if self._running else 0.25)
            self.wake.clear()

    def _fill(self) -> None:
        while len(self._running) < self.settings.workers and not self._stop.is_set():
            job = queue.claim_next(self.factory, self.worker_id)
            if job is None:
                return
            with self.factory() as db:  # the documents as text: the solver process parses them, not this one
                ids = job.session_ids or [job.session_id]
                texts = [crud.session_text(db, i) for i in ids]
                documents = texts if all(t is not None for t in texts) else None
            document = None if documents is None else (documents[0] if len(documents) == 1 else documents)
            if document is None:
                queue.finish(
                    self.factory,
                    job.id,
                    self.worker_id,
                    error={"title": "Session missing", "detail": "the session was deleted"},
                )
                continue
            assert self._pool is not None
            future = self._pool.submit(solve, document, job.options or {})
            future.add_done_callback(lambda _f: self.wake.set())
            self._running[job.id] = _Running(job.id, future, time.monotonic())
            log.info("job %s started on %s", job.id, self.worker_id)

    def _collect(self) -> None:
        broken = False
        for job_id, run in list(self._running.items()):
            elapsed = time.monotonic() - run.started
            if run.future.done():
                del self._running[job_id]
                try:
                    outcome = run.future.result()
                except BrokenProcessPool:
                    broken = True
                    queue.release(self.factory, job_id, self.worker_id, "solver process died")
                    continue
                except Exception as exc:  # an unexpected solver bug: fail the job, keep the service
                    log.exception("job %s raised", job_id)
                    outcome = {
                        "ok": False,
                        "error": {"title": "Calibration failed", "detail": f"{type(exc).__name__}: {exc}"},
                    }
                self._store(job_id, outcome, elapsed)
            elif elapsed > self.settings.job_timeout_s:
                del self._running[job_id]
                self._store(
                    job_id,
                    {
                        "ok": False,
                        "error": {
                            "title": "Calibration timed out",
                            "detail": f"the solve exceeded the time limit of {self.settings.job_timeout_s:g} s",
                        },
                    },
                    elapsed,
                )
                broken = True
        if broken:
            # restart the pool; the other jobs running in it are innocent: back to the queue, no attempt spent
            self._kill_pool()
            for job_id in list(self._running):
                queue.release(self.factory, job_id, self.worker_id, "pool restarted", count_attempt=False)
                del self._running[job_id]
            self._pool = self._new_pool()

    def _store(self, job_id: int, outcome: dict, elapsed: float) -> None:
        if outcome.get("ok"):
            error = outcome.get("not_usable")  # the result is stored; the job fails with the gate's reasons
            stored = queue.finish(
                self.factory,
                job_id,
                self.worker_id,
                result=outcome["result"],
                error=error,
                solve_seconds=outcome["seconds"],
                summary=self._summary(job_id, outcome, error is None),
            )
            status = "failed" if error else "succeeded"
        else:
            stored = queue.finish(self.factory, job_id, self.worker_id, error=outcome["error"], solve_seconds=elapsed)
            status = "failed"
        if not stored:
            log.warning("job %s was taken over by another worker; outcome dropped", job_id)
        elif self._on_finished:
            self._on_finished(status, elapsed)
        log.info("job %s %s in %.3f s", job_id, status, elapsed)

    def _summary(self, job_id: int, outcome: dict, succeeded: bool) -> dict | None:
        """The result's summary with its drift against the previous comparable calibration (computed here, once,
        before the job is marked done: no page view recomputes it)."""
        from app.db.models import CalibrationJob
        from app.services.summary import summary_with_drift
        from factors.result.document import CalibrationResult

        summary = outcome["summary"]  # computed in the solver process
        if not succeeded:  # a result the gate rejected is no drift baseline, and has none
            return summary
        try:
            with self.factory() as db:
                job = db.get(CalibrationJob, job_id)
                result = outcome["result"]
                return summary_with_drift(db, job, summary, lambda: CalibrationResult.from_dict(json.loads(result)))
        except Exception as exc:  # never lose a result, nor its key figures, for its drift
            log.warning("job %s: no drift (%s: %s)", job_id, type(exc).__name__, exc)
            return {**summary, "drift": {"note": f"drift not computed: {type(exc).__name__}"}}
