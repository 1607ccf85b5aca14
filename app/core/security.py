"""API token: loading or generating it, constant-time checks, browser session cookies.

The token comes from ``SUBCAL_API_TOKEN``; when unset it is generated once into
``<data_dir>/api_token`` with mode 0600 and its location (never its value) is
logged. A browser session cookie is ``id.expiry.signature``: a random 128-bit id
per sign-in, its expiry, and an HMAC of both keyed by the token, so rotating the
token ends every browser session, and two sign-ins never share a cookie. Sign-out
remembers the id of a cookie this server signed (never an unverified value)
until it would have expired; the revocations are a dict (O(1) per request),
pruned of expired entries at most once a minute.
"""

from __future__ import annotations

import hashlib
import hmac
import logging
import os
import re
import secrets
import stat
import threading
import time
from pathlib import Path

log = logging.getLogger("subcal.security")
SESSION_COOKIE = "subcal_session"
SESSION_SECONDS = 8 * 3600


def load_or_create_token(data_dir: Path, configured: str | None) -> str:
    """The API token: ``configured`` if given, else the one stored in ``data_dir`` (created once)."""
    if configured:
        return configured
    path = data_dir / "api_token"
    if path.exists():
        mode = stat.S_IMODE(path.stat().st_mode)
        if mode & 0o077:
            os.chmod(path, 0o600)
            log.warning("api token file %s was readable by others (mode %o); set to 0600", path, mode)
        token = path.read_text().strip()
        if token:
            log.info("api token read from %s", path)
            return token
    data_dir.mkdir(parents=True, exist_ok=True)
    token = secrets.token_urlsafe(32)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as fh:
        fh.write(token + "\n")
    os.chmod(path, 0o600)
    log.info("api token generated into %s (mode 0600)", path)
    return token


def token_matches(presented: str | None, token: str) -> bool:
    """Constant-time comparison of a presented token with the real one."""
    if not presented:
        return False
    return hmac.compare_digest(presented.encode(), token.encode())


_COOKIE = re.compile(r"^([0-9a-f]{32})\.([0-9]{1,12})\.([0-9a-f]{64})$")  # session id . expiry . signature
_revoked: dict[str, int] = {}  # session id -> expiry, for sessions ended by logout before their time
_revoked_lock = threading.Lock()
_next_prune = [0.0]
PRUNE_EVERY_S = 60.0


def make_session_cookie(token: str, now: float | None = None) -> str:
    """A browser session value ``id.expiry.signature``: a random 128-bit id per sign-in, valid SESSION_SECONDS."""
    session_id = secrets.token_hex(16)
    expiry = int((now or time.time()) + SESSION_SECONDS)
    return f"{session_id}.{expiry}.{_signature(token, session_id, expiry)}"


def _signature(token: str, session_id: str, expiry: int | str) -> str:
    return hmac.new(token.encode(), f"session:{session_id}:{expiry}".encode(), hashlib.sha256).hexdigest()


def _verified(value: str | None, token: str, now: float) -> tuple[str, int] | None:
    """(session id, expiry) of a cookie signed with ``token`` and unexpired, else None."""
    match = _COOKIE.match(value or "")
    if not match:
        return None
    session_id, expiry_text, sig = match.groups()
    if int(expiry_text) < now or not hmac.compare_digest(sig, _signature(token, session_id, expiry_text)):
        return None
    return session_id, int(expiry_text)


def revoke_session_cookie(value: str | None, token: str) -> bool:
    """End a browser session now (logout). Only a cookie this server signed, unexpired, is remembered (until
    it would have expired); returns whether it was."""
    now = time.time()
    verified = _verified(value, token, now)
    with _revoked_lock:
        if now >= _next_prune[0]:  # expired revocations are forgotten, at most once a minute
            for session_id, expiry in list(_revoked.items()):
                if expiry < now:
                    del _revoked[session_id]
            _next_prune[0] = now + PRUNE_EVERY_S
        if verified is not None:
            _revoked[verified[0]] = verified[1]
    return verified is not None


def session_cookie_valid(value: str | None, token: str, now: float | None = None) -> bool:
    """True for an unexpired, unrevoked cookie signed with ``token`` (anything malformed is simply invalid)."""
    verified = _verified(value, token, now or time.time())
    return verified is not None and verified[0] not in _revoked  # a dict lookup: O(1), no lock needed to read


MAX_COOKIE_HEADER_BYTES = 65_536  # h11's cap on all headers: a longer Cookie header is not read at all


def session_cookie(header: bytes | str | None) -> str | None:
    """The value of the ``subcal_session`` cookie in a raw ``Cookie`` header, or None.

    Linear in the header's length, reading nothing but that one cookie: ``http.cookies.SimpleCookie``
    (and Starlette's ``request.cookies``, which unquotes every value) take quadratic time on values
    of many ``\\"`` characters, so one client could stall the event loop for seconds. Our cookie's value
    is ``[0-9a-f.]`` only, never quoted; anything else is simply not a valid session.
    """
    if not header:
        return None
    if isinstance(header, str):
        header = header.encode("latin-1", "replace")
    if len(header) > MAX_COOKIE_HEADER_BYTES:
        return None
    name = SESSION_COOKIE.encode() + b"="
    for part in header.split(b";"):
        part = part.strip()
        if part.startswith(name):
            return part[len(name) :].decode("latin-1")
    return None


def authorized(headers: dict[bytes, bytes], method: str, token: str) -> bool:
    """A request's raw ASGI headers carry the token (``Authorization: Bearer``) or, for GET, a valid session cookie."""
    scheme, _, presented = headers.get(b"authorization", b"").decode("latin-1").partition(" ")
    if scheme.lower() == "bearer" and token_matches(presented.strip(), token):
        return True
    if method != "GET":
        return False
    return session_cookie_valid(session_cookie(headers.get(b"cookie")), token)


def request_session_cookie(request) -> str | None:
    """``session_cookie`` of a Starlette request (never ``request.cookies``: see :func:`session_cookie`)."""
    return session_cookie(request.headers.get("cookie"))
