"""Service settings (pydantic-settings, environment prefix ``SUBCAL_``)."""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict


class Settings(BaseSettings):
    """Configuration of the REST service and its job workers.

    Every field is read from ``SUBCAL_<NAME>`` (e.g. ``SUBCAL_DATA_DIR``).
    """

    model_config = SettingsConfigDict(env_prefix="SUBCAL_", extra="ignore")

    data_dir: Path = Field(Path("data"), description="SQLite file, generated token and logs live here")
    database_url: str | None = Field(None, description="default: SQLite file subcal.db in data_dir")
    api_token: str | None = Field(None, description="bearer token; generated into data_dir when unset")
    workers: int = Field(2, ge=1, le=64, description="solver processes")
    max_samples: int = Field(100_000, ge=7, description="samples per session at most")
    max_body_bytes: int = Field(64 * 1024 * 1024, ge=1024, description="request body size at most")
    job_timeout_s: float = Field(600.0, gt=0, description="a calibration running longer fails")
    queue_limit: int = Field(1000, ge=1, description="queued jobs at most; beyond it POST answers 503")
    job_lease_s: float = Field(30.0, gt=0, description="a running job whose worker is silent this long is re-run")
    cors_origins: list[str] = Field(default_factory=list, description="CORS is off unless origins are listed")
    log_level: str = "INFO"
    run_workers: bool = Field(True, description="run the job dispatcher inside the API process")
    db_lock_timeout_s: float = Field(
        5.0, gt=0, le=120, description="a write waits this long for another process's lock, then 503"
    )
    header_timeout_s: float = Field(10.0, gt=0, le=300, description="a connection's request headers are due within")
    body_timeout_s: float = Field(30.0, gt=0, le=3600, description="a request's body is due within, after its headers")
    max_connections: int = Field(1000, ge=10, le=100_000, description="concurrent connections; beyond them 503")
    max_connections_per_client: int = Field(
        64, ge=2, le=100_000, description="connections of one client address; a new one closes its oldest idle one"
    )

    @property
    def resolved_database_url(self) -> str:
        """The database URL in use (SQLite in the data directory by default)."""
        if self.database_url:
            return self.database_url
        return f"sqlite:///{(self.data_dir / 'subcal.db').resolve()}"


@lru_cache
def get_settings() -> Settings:
    """Settings from the environment, read once per process."""
    return Settings()
