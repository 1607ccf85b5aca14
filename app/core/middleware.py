"""ASGI middleware of the service (pure ASGI, no BaseHTTPMiddleware).

* :class:`AuthMiddleware`: the token is checked before any body is read: a
  ``/v1`` request without a valid bearer token (or, for GET, session cookie) is
  answered 401 at once and its connection closed, its body never read or parsed.
* :class:`BodyLimitMiddleware`: a body over ``max_bytes`` is answered 413
  whether announced by Content-Length or streamed in chunks; the body is read
  up to the limit before the app sees it, so no route ever parses half of one.
  Outside ``/v1`` (the login form, sign-out) the limit is ``FORM_MAX_BYTES``.
* :class:`ObserveMiddleware`: request counts and durations per route (methods
  outside the standard set share one label, so junk methods cannot grow the
  metrics), an access log line per request (never the token, cookie or body),
  an ``X-Request-ID``, and security headers on every HTML page.
"""

from __future__ import annotations

import asyncio
import json
import logging
import time
import uuid

from app.core.formats import json_body_unencodable
from app.core.metrics import Metrics

access_log = logging.getLogger("subcal.access")
METHODS = {"GET", "POST", "PUT", "PATCH", "DELETE", "HEAD", "OPTIONS"}
HTML_HEADERS = [
    (b"content-security-policy", b"default-src 'self'; img-src 'self' data:; style-src 'self' 'unsafe-inline'"),
    (b"x-frame-options", b"DENY"),
    (b"x-content-type-options", b"nosniff"),
    (b"referrer-policy", b"no-referrer"),
]


NOSNIFF = (b"x-content-type-options", b"nosniff")
VALUES_PER_SAMPLE = 24  # commas of one sample at most: 6 legs, a pose (6, or 3 + 4 as a quaternion), conditions
DOCUMENT_VALUES = 70_000  # and of the rest: metadata (at most 64 KiB), geometry, noise, options


def values_for(max_samples: int) -> int:
    """Commas a JSON body may hold: ``max_samples`` samples and the rest of a document around them."""
    return VALUES_PER_SAMPLE * max_samples + DOCUMENT_VALUES


FORM_MAX_BYTES = 16_384  # the login form and sign-out: a token, never more


class AuthMiddleware:
    """401 for unauthenticated ``/v1`` requests before their body is read (module docstring).

    The route dependency :func:`app.api.deps.require_token` checks again (and tests override it);
    ``token_of(app)`` is the token the app serves with, or None before start-up finished.
    """

    def __init__(self, app, token_of):
        self.app, self.token_of = app, token_of

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http" or not scope.get("path", "").startswith("/v1"):
            return await self.app(scope, receive, send)
        from app.core.security import authorized

        token = self.token_of(scope.get("app"))
        headers = dict(scope.get("headers") or [])
        method = scope.get("method", "")
        if token is None or authorized(headers, method, token):
            return await self.app(scope, receive, send)
        if method == "GET" and b"text/html" in headers.get(b"accept", b"") and b"authorization" not in headers:
            # a browser navigating without a session: to the login page, not a JSON 401
            await _send_problem(send, 303, "See other", "sign in first", [(b"location", b"/login")])
            return
        await _send_problem(
            send,
            401,
            "Unauthorized",
            "missing or wrong bearer token",
            [(b"www-authenticate", b"Bearer"), (b"connection", b"close")],
        )


class BodyLimitMiddleware:
    """Reject bodies above ``max_bytes`` with a 413 problem document, by header or while streaming, and
    bodies not received within ``body_timeout_s`` of the headers with a 408 (a client trickling one byte at
    a time must not hold a connection and a request slot for ever)."""

    def __init__(self, app, max_bytes: int, body_timeout_s: float = 30.0, max_values: int | None = None):
        self.app, self.max_bytes, self.body_timeout_s = app, max_bytes, body_timeout_s
        self.max_values = max_values

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        limit = self.max_bytes if scope.get("path", "").startswith("/v1") else min(self.max_bytes, FORM_MAX_BYTES)
        length = dict(scope.get("headers") or []).get(b"content-length")
        if length is not None and (not length.isdigit() or len(length) > 18 or int(length) > limit):
            return await self._reject(send, limit)
        headers = scope.get("headers") or []
        content_type = dict(headers).get(b"content-type", b"")
        json_body = not content_type.startswith(b"text/csv")  # a CSV row's commas are its columns, however many
        chunks, seen, commas, more = [], 0, 0, True
        deadline = time.monotonic() + self.body_timeout_s
        while more:
            try:
                message = await asyncio.wait_for(receive(), max(0.0, deadline - time.monotonic()))
            except TimeoutError:
                detail = f"the request body did not arrive within {self.body_timeout_s:g} s"
                return await _send_problem(send, 408, "Request timeout", detail, [(b"connection", b"close")])
            if message["type"] != "http.request":  # the client went away
                return await self.app(scope, _replay([message]), send)
            chunk = message.get("body", b"")
            seen += len(chunk)
            if seen > limit:
                return await self._reject(send, limit)
            commas += chunk.count(b",") if json_body else 0
            if self.max_values is not None and commas > self.max_values:
                # more values than the sample limit allows: refused as soon as the count is passed, before the rest
                # is read or a Python object built (a 60 MiB list of floats cost +378 MiB to parse before its 422)
                detail = f"the body holds more values than {self.max_values:,} (the sample limit's worth): send fewer"
                return await _send_problem(send, 413, "Payload too large", detail, [(b"connection", b"close")])
            chunks.append(chunk)
            more = message.get("more_body", False)
        body = {"type": "http.request", "body": b"".join(chunks), "more_body": False}
        if body["body"].strip() and not any(name == b"content-type" for name, _ in headers):
            # a client that forgot the header: its body is read as the JSON the API speaks, not refused unnamed
            scope = {**scope, "headers": [*headers, (b"content-type", b"application/json")]}
        if (field := json_body_unencodable(body["body"])) is not None:
            # a lone surrogate stored would break every page and answer that shows it: refused at the door
            detail = f"{field}: not valid Unicode text (a lone surrogate escape such as \\ud800); send UTF-8 text"
            return await _send_problem(send, 422, "Invalid input", detail, [], field=field)
        await self.app(scope, _replay([body], receive), send)

    async def _reject(self, send, limit: int):
        detail = f"request body exceeds the limit of {limit} bytes"
        await _send_problem(send, 413, "Payload too large", detail, [(b"connection", b"close")])


async def _send_problem(
    send, status: int, title: str, detail: str, headers: list[tuple[bytes, bytes]], field: str | None = None
) -> None:
    """A complete problem+json response, sent from the middleware (the app never runs)."""
    problem = {"type": "about:blank", "title": title, "status": status, "detail": detail}
    if field is not None:
        problem["field"] = field
    body = json.dumps(problem).encode()
    await send(
        {
            "type": "http.response.start",
            "status": status,
            "headers": [
                (b"content-type", b"application/problem+json"),
                (b"content-length", str(len(body)).encode()),
                *headers,
            ],
        }
    )
    await send({"type": "http.response.body", "body": body})


def _replay(messages: list[dict], then=None):
    """A receive callable that hands out ``messages`` first, then defers to ``then`` (disconnects)."""
    pending = list(messages)

    async def receive():
        if pending:
            return pending.pop(0)
        if then is not None:
            return await then()
        return {"type": "http.disconnect"}

    return receive


class HeadMiddleware:
    """``HEAD`` answered for every ``GET`` route: the app runs the GET, the body is dropped (RFC 9110 9.3.2)."""

    def __init__(self, app):
        self.app = app

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http" or scope.get("method") != "HEAD":
            return await self.app(scope, receive, send)

        async def send_headers_only(message):
            if message["type"] == "http.response.body":
                message = {**message, "body": b""}
            await send(message)

        await self.app({**scope, "method": "GET"}, receive, send_headers_only)


class ObserveMiddleware:
    """Metrics, access log, request id and HTML security headers (module docstring)."""

    def __init__(self, app, metrics: Metrics):
        self.app, self.metrics = app, metrics

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        request_id = uuid.uuid4().hex[:12]
        t0 = time.perf_counter()
        status = {"code": 500}

        async def send_wrapper(message):
            if message["type"] == "http.response.start":
                status["code"] = message["status"]
                headers = list(message.get("headers", []))
                headers.append((b"x-request-id", request_id.encode()))
                content_type = dict(headers).get(b"content-type", b"")
                if content_type.startswith(b"text/html"):
                    headers += HTML_HEADERS
                elif not any(name == b"x-content-type-options" for name, _ in headers):
                    headers.append(NOSNIFF)  # JSON and text answers too: never sniffed into HTML
                message = {**message, "headers": headers}
            await send(message)

        try:
            await self.app(scope, receive, send_wrapper)
        finally:
            self._record(scope, status["code"], time.perf_counter() - t0, request_id)

    def _record(self, scope, status: int, seconds: float, request_id: str) -> None:
        route = scope.get("route")
        route_path = getattr(route, "path", "unmatched")
        method = scope.get("method", "")
        label = method if method in METHODS else "other"
        self.metrics.requests.labels(label, route_path, str(status)).inc()
        self.metrics.request_seconds.labels(route_path).observe(seconds)
        client = scope.get("client")
        access_log.info(
            "request",
            extra={
                "fields": {
                    "request_id": request_id,
                    "method": label,
                    "path": scope.get("path", ""),
                    "status": status,
                    "duration_ms": round(seconds * 1e3, 2),
                    "client": client[0] if client else None,
                }
            },
        )
