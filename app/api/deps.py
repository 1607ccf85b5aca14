"""FastAPI dependencies as ``Annotated`` aliases: database session, settings, auth."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Annotated

from fastapi import Depends, HTTPException, Request
from sqlalchemy.orm import Session

from app.core.config import Settings
from app.core.security import SESSION_COOKIE, session_cookie_valid, token_matches


def get_db(request: Request) -> Iterator[Session]:
    """A database session per request."""
    with request.app.state.sessionmaker() as db:
        yield db


def get_settings(request: Request) -> Settings:
    """The app's settings."""
    return request.app.state.settings


def require_token(request: Request) -> None:
    """Bearer token on every /v1 call; the browser session cookie is accepted for GET."""
    token = request.app.state.api_token
    header = request.headers.get("authorization", "")
    scheme, _, presented = header.partition(" ")
    if scheme.lower() == "bearer" and token_matches(presented.strip(), token):
        return
    if request.method == "GET" and session_cookie_valid(request.cookies.get(SESSION_COOKIE), token):
        return
    raise HTTPException(401, "missing or wrong bearer token", headers={"WWW-Authenticate": "Bearer"})


SessionDep = Annotated[Session, Depends(get_db)]
SettingsDep = Annotated[Settings, Depends(get_settings)]
