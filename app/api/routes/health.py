"""``/health`` (open) and ``/metrics`` (Prometheus text)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Depends, Request, Response
from sqlalchemy import text

from app.api.deps import SessionDep
from app.api.schemas.documents import Health
from app.core.metrics import Metrics
from app.jobs.queue import queue_length
from kinematics import __version__

router = APIRouter(tags=["health"])


@router.get("/health", response_model=Health)
def health(db: SessionDep) -> Health:
    """Liveness and database connectivity (no authentication)."""
    try:
        db.execute(text("SELECT 1"))
        database = "ok"
    except Exception:
        database = "unavailable"
    return Health(status="ok" if database == "ok" else "degraded", version=__version__, database=database)


def get_metrics(request: Request) -> Metrics:
    """The app's metrics registry."""
    return request.app.state.metrics


@router.get("/metrics", response_class=Response, responses={200: {"content": {"text/plain": {}}}})
def metrics(m: Annotated[Metrics, Depends(get_metrics)], db: SessionDep) -> Response:
    """Prometheus metrics: requests, request and job durations, queue length."""
    from prometheus_client import CONTENT_TYPE_LATEST, generate_latest

    m.queue_length.set(queue_length(db))
    return Response(generate_latest(m.registry), media_type=CONTENT_TYPE_LATEST)
