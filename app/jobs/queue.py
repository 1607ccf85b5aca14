"""The persistent job queue: enqueue, claim, heartbeat, finish, recover.

Jobs live in the ``calibrations`` table with status ``queued -> running ->
succeeded | failed``. A worker claims the oldest queued job (PostgreSQL:
``SELECT ... FOR UPDATE SKIP LOCKED``, so several workers on several machines
share the queue; SQLite: a single conditional UPDATE, atomic under its one
writer). A running job whose worker stopped sending heartbeats for the lease
time is queued again, so a killed server or worker loses nothing.
"""

from __future__ import annotations

import threading
from datetime import timedelta
from typing import Any

from sqlalchemy import func, select, text, update
from sqlalchemy.orm import Session, sessionmaker

from app.db.models import CalibrationJob, utcnow

MAX_ATTEMPTS = 3
ENQUEUE_LOCK_KEY = 0x5B_CA_1  # advisory lock of the count-and-insert (PostgreSQL)


class QueueFull(Exception):
    """The queue holds ``queue_limit`` jobs already."""


def queue_length(db: Session) -> int:
    """Number of queued jobs."""
    return int(db.scalar(select(func.count()).select_from(CalibrationJob).where(CalibrationJob.status == "queued")))


_enqueue_lock = threading.Lock()


def enqueue(
    db: Session,
    session_id: int,
    actuator_id: int,
    options: dict[str, Any],
    queue_limit: int,
    session_ids: list[int] | None = None,
    commit: bool = True,
) -> CalibrationJob:
    """Add a queued job (committed, or with ``commit=False`` flushed within the caller's transaction, which
    then holds the count's lock until it commits); raises QueueFull beyond ``queue_limit``, after rolling
    back the whole transaction (nothing the caller added in it is stored).

    ``session_ids``: several sessions calibrated together (``session_id`` is the first).

    The count and the insert are one atomic step: a lock within this process, and for
    PostgreSQL (several API processes) a transaction-scoped advisory lock as well.
    """
    with _enqueue_lock:
        if db.get_bind().dialect.name == "postgresql":
            db.execute(text("SELECT pg_advisory_xact_lock(:key)"), {"key": ENQUEUE_LOCK_KEY})
        if queue_length(db) >= queue_limit:
            db.rollback()
            raise QueueFull
        job = CalibrationJob(
            session_id=session_id,
            session_ids=session_ids,
            actuator_id=actuator_id,
            status="queued",
            options=options,
            attempts=0,
        )
        db.add(job)
        if commit:
            db.commit()
        else:
            db.flush()
        return job


def claim_next(factory: sessionmaker, worker_id: str) -> CalibrationJob | None:
    """Atomically move the oldest queued job to running for ``worker_id``."""
    with factory() as db:
        now = utcnow()
        if db.get_bind().dialect.name == "postgresql":
            job = db.scalar(
                select(CalibrationJob)
                .where(CalibrationJob.status == "queued")
                .order_by(CalibrationJob.id)
                .limit(1)
                .with_for_update(skip_locked=True)
            )
            if job is None:
                db.rollback()
                return None
            job.status, job.worker_id, job.started_at, job.heartbeat_at = "running", worker_id, now, now
            job.attempts += 1
            db.commit()
            return job
        oldest = select(CalibrationJob.id).where(CalibrationJob.status == "queued").order_by(CalibrationJob.id).limit(1)
        job_id = db.scalar(oldest)
        if job_id is None:
            return None
        claimed = db.execute(
            update(CalibrationJob)
            .where(CalibrationJob.id == job_id, CalibrationJob.status == "queued")
            .values(
                status="running",
                worker_id=worker_id,
                started_at=now,
                heartbeat_at=now,
                attempts=CalibrationJob.attempts + 1,
            )
        ).rowcount
        db.commit()
        return db.get(CalibrationJob, job_id) if claimed else None


def heartbeat(factory: sessionmaker, job_ids: list[int], worker_id: str) -> None:
    """Refresh the lease of this worker's running jobs."""
    if not job_ids:
        return
    with factory() as db:
        db.execute(
            update(CalibrationJob)
            .where(CalibrationJob.id.in_(job_ids), CalibrationJob.worker_id == worker_id)
            .values(heartbeat_at=utcnow())
        )
        db.commit()


def finish(
    factory: sessionmaker,
    job_id: int,
    worker_id: str,
    result: dict[str, Any] | None = None,
    error: dict[str, Any] | None = None,
    solve_seconds: float | None = None,
    summary: dict[str, Any] | None = None,
) -> bool:
    """Store the outcome of a job this worker still owns (its result's summary beside it). Returns False if it
    lost the job."""
    with factory() as db:
        n = db.execute(
            update(CalibrationJob)
            .where(
                CalibrationJob.id == job_id, CalibrationJob.worker_id == worker_id, CalibrationJob.status == "running"
            )
            .values(
                status="succeeded" if error is None else "failed",
                result=result,
                summary=summary,
                error=error,
                finished_at=utcnow(),
                solve_seconds=solve_seconds,
            )
        ).rowcount
        db.commit()
        return bool(n)


def release(factory: sessionmaker, job_id: int, worker_id: str, reason: str, count_attempt: bool = True) -> None:
    """Give a running job back to the queue (its worker process died), or fail it after MAX_ATTEMPTS.

    ``count_attempt`` False: the job did nothing wrong (another job's time-out restarted the pool).
    """
    with factory() as db:
        job = db.get(CalibrationJob, job_id)
        if job is None or job.status != "running" or job.worker_id != worker_id:
            return
        if not count_attempt:
            job.attempts = max(0, job.attempts - 1)
        if job.attempts >= MAX_ATTEMPTS:
            job.status, job.finished_at = "failed", utcnow()
            job.error = {
                "title": "Calibration failed",
                "detail": f"the solver process died {job.attempts} times ({reason})",
            }
        else:
            job.status, job.worker_id = "queued", None
        db.commit()


def requeue_stale(factory: sessionmaker, lease_s: float, everything: bool = False) -> int:
    """Queue again running jobs whose heartbeat is older than ``lease_s`` (all of them if ``everything``).

    A job that has used up its MAX_ATTEMPTS fails instead (it may be what brings its workers down).
    """
    with factory() as db:
        stale = CalibrationJob.status == "running"
        if not everything:
            stale = stale & (CalibrationJob.heartbeat_at < utcnow() - timedelta(seconds=lease_s))
        db.execute(
            update(CalibrationJob)
            .where(stale, CalibrationJob.attempts >= MAX_ATTEMPTS)
            .values(
                status="failed",
                worker_id=None,
                finished_at=utcnow(),
                error={"title": "Calibration failed", "detail": f"its worker stopped {MAX_ATTEMPTS} times"},
            )
        )
        n = db.execute(update(CalibrationJob).where(stale).values(status="queued", worker_id=None)).rowcount
        db.commit()
        return int(n)
