"""HTTP connections that cannot be held open: a deadline for the request headers, then keep-alive.

uvicorn's h11 protocol times a connection out only between requests (``timeout_keep_alive``,
scheduled once a response is complete, cancelled by any data that arrives). A client that
connects and never finishes its headers, or trickles them, is never timed out. This protocol
adds a deadline: a connection must complete each request's headers within ``HEADER_TIMEOUT_S``
of connecting (or of the previous response), else it is closed. ``serve`` also sets a keep-alive
timeout and a cap on concurrent connections (uvicorn's ``limit_concurrency``: beyond it new
requests are answered 503).
"""

from __future__ import annotations

import asyncio

from uvicorn.protocols.http.h11_impl import H11Protocol

HEADER_TIMEOUT_S = 10.0  # default of SUBCAL_HEADER_TIMEOUT_S
KEEP_ALIVE_S = 5


class HeaderDeadlineProtocol(H11Protocol):
    """:class:`H11Protocol` with a deadline for each request's headers (module docstring)."""

    header_timeout_s = HEADER_TIMEOUT_S

    def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
        super().connection_made(transport)
        self._timed_cycle = None
        self._arm()

    def _arm(self) -> None:
        self._disarm()
        self._header_deadline = self.loop.call_later(self.header_timeout_s, self._header_timeout)

    def _disarm(self) -> None:
        deadline = getattr(self, "_header_deadline", None)
        if deadline is not None:
            deadline.cancel()
        self._header_deadline = None

    def data_received(self, data: bytes) -> None:
        super().data_received(data)
        if self.cycle is not None and self.cycle is not self._timed_cycle:
            self._disarm()  # a new request's headers are complete: its body and the app have their own limits

    def on_response_complete(self) -> None:
        self._timed_cycle = self.cycle
        super().on_response_complete()
        if not self.transport.is_closing():
            self._arm()  # the next request's headers are due within the deadline too

    def connection_lost(self, exc: Exception | None) -> None:
        self._disarm()
        super().connection_lost(exc)

    def _header_timeout(self) -> None:
        self._header_deadline = None
        if not self.transport.is_closing():
            self.transport.close()
