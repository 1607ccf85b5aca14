"""Prometheus metrics of one app instance (own registry, so tests can build many apps)."""

from __future__ import annotations

from prometheus_client import CollectorRegistry, Counter, Gauge, Histogram


class Metrics:
    """Request counts and durations, job durations, queue length."""

    def __init__(self) -> None:
        self.registry = CollectorRegistry()
        self.requests = Counter(
            "subcal_http_requests_total", "HTTP requests", ["method", "route", "status"], registry=self.registry
        )
        self.request_seconds = Histogram(
            "subcal_http_request_duration_seconds", "HTTP request duration", ["route"], registry=self.registry
        )
        self.job_seconds = Histogram(
            "subcal_job_duration_seconds",
            "calibration job duration (claim to stored)",
            ["status"],
            buckets=(0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1, 2.5, 5, 10, 30, 60, 300, 600),
            registry=self.registry,
        )
        self.queue_length = Gauge("subcal_queue_length", "queued calibration jobs", registry=self.registry)

    def job_finished(self, status: str, seconds: float) -> None:
        """Record one finished job."""
        self.job_seconds.labels(status=status).observe(seconds)
