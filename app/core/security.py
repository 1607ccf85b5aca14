"""API token: loading or generating it, constant-time checks, browser session cookies.

The token comes from ``SUBCAL_API_TOKEN``; when unset it is generated once into
``<data_dir>/api_token`` with mode 0600 and its location (never its value) is
logged. Browser sessions carry an HMAC of an expiry time keyed by the token, so
rotating the token also ends every browser session.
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


def make_session_cookie(token: str, now: float | None = None) -> str:
    """A browser session value ``expiry.signature`` valid for SESSION_SECONDS."""
    expiry = int((now or time.time()) + SESSION_SECONDS)
    sig = hmac.new(token.encode(), f"session:{expiry}".encode(), hashlib.sha256).hexdigest()
    return f"{expiry}.{sig}"


_COOKIE = re.compile(r"^([0-9]{1,12})\.([0-9a-f]{64})$")  # ASCII digits only: int() of other digits fails
_revoked: dict[str, int] = {}  # cookie -> expiry, for cookies ended by logout before their time
_revoked_lock = threading.Lock()


def revoke_session_cookie(value: str | None) -> None:
    """End a browser session now (logout); remembered by this server process until the cookie expires."""
    match = _COOKIE.match(value or "")
    if match:
        with _revoked_lock:
            now = time.time()
            for cookie, expiry in list(_revoked.items()):
                if expiry < now:
                    del _revoked[cookie]
            _revoked[value] = int(match.group(1))


def session_cookie_valid(value: str | None, token: str, now: float | None = None) -> bool:
    """True for an unexpired, unrevoked cookie signed with ``token`` (anything malformed is simply invalid)."""
    match = _COOKIE.match(value or "")
    if not match:
        return False
    expiry_text, sig = match.groups()
    if int(expiry_text) < (now or time.time()) or value in _revoked:
        return False
    expected = hmac.new(token.encode(), f"session:{expiry_text}".encode(), hashlib.sha256).hexdigest()
    return hmac.compare_digest(sig, expected)
