"""``/health`` (open) and ``/metrics`` (Prometheus text)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Depends, Request, Response
from sqlalchemy import text

from app.api.deps import SessionDep
from app.api.schemas.health import Health
from app.core.metrics import Metrics
from app.jobs.queue import queue_length
from kinematics import __version__

router = APIRouter(tags=["health"])


@router.get("/health", response_model=Health)
def health(request: Request, db: SessionDep) -> Health:
    """Liveness, database connectivity and whether the solver processes are ready (no authentication). Answers
    as soon as the service listens: the solver processes start in the background (``solvers: starting``)."""
    try:
        db.execute(text("SELECT 1"))
        database = "ok"
    except Exception:
        database = "unavailable"
    dispatcher = getattr(request.app.state, "dispatcher", None)
    solvers = "none" if dispatcher is None else "ready" if dispatcher.ready.is_set() else "starting"
    status = "ok" if database == "ok" else "degraded"
    return Health(status=status, version=__version__, database=database, solvers=solvers)


def get_metrics(request: Request) -> Metrics:
    """The app's metrics registry."""
    return request.app.state.metrics


@router.get("/metrics", response_class=Response, responses={200: {"content": {"text/plain": {}}}})
def metrics(m: Annotated[Metrics, Depends(get_metrics)], db: SessionDep) -> Response:
    """Prometheus metrics: requests, request and job durations, queue length."""
    from prometheus_client import CONTENT_TYPE_LATEST, generate_latest

    m.queue_length.set(queue_length(db))
    return Response(generate_latest(m.registry), media_type=CONTENT_TYPE_LATEST)
