"""HTTP connections that cannot be held open: a deadline for the request headers, then keep-alive.

uvicorn's h11 protocol times a connection out only between requests (``timeout_keep_alive``,
scheduled once a response is complete, cancelled by any data that arrives). A client that
connects and never finishes its headers, or trickles them, is never timed out. This protocol
adds a deadline: a connection must complete each request's headers within ``HEADER_TIMEOUT_S``
of connecting (or of the previous response), else it is closed. ``serve`` also sets a keep-alive
timeout and a cap on concurrent connections (uvicorn's ``limit_concurrency``: beyond it new
requests are answered 503).

One client must not use up that cap (SECURITY.md, "per-client limits"): a connection with no request
in progress is *idle*, and a new connection first closes the oldest idle connection of its client
address when that address holds ``per_client`` connections, then the oldest idle connection of any
client when the server holds ``idle_cap`` (the global cap less a reserve). A flood of idle
connections therefore only ever evicts itself, and a new request still finds room below the cap.
"""

from __future__ import annotations

import asyncio
from collections import OrderedDict

from uvicorn.protocols.http.h11_impl import H11Protocol

HEADER_TIMEOUT_S = 10.0  # default of SUBCAL_HEADER_TIMEOUT_S
KEEP_ALIVE_S = 5
PER_CLIENT = 64  # default of SUBCAL_MAX_CONNECTIONS_PER_CLIENT


def reserve_of(max_connections: int) -> int:
    """Connections kept free for new requests below the global cap: a tenth, at least 5."""
    return max(5, max_connections // 10)


class _Registry:
    """Open connections of one server, idle ones in the order they became idle (oldest first)."""

    def __init__(self) -> None:
        self.idle: OrderedDict[HeaderDeadlineProtocol, None] = OrderedDict()
        self.by_client: dict[str, set[HeaderDeadlineProtocol]] = {}

    def open(self, conn: HeaderDeadlineProtocol) -> None:
        self.by_client.setdefault(conn.client_host, set()).add(conn)
        self.idle[conn] = None

    def close(self, conn: HeaderDeadlineProtocol) -> None:
        self.idle.pop(conn, None)
        mine = self.by_client.get(conn.client_host)
        if mine is not None:
            mine.discard(conn)
            if not mine:
                del self.by_client[conn.client_host]

    def evict_for(self, conn: HeaderDeadlineProtocol, per_client: int, idle_cap: int, total: int) -> None:
        """Close the oldest idle connections until ``conn``'s client and the server are within their caps."""
        mine = self.by_client.get(conn.client_host, set())
        if len(mine) > per_client:
            self._close_oldest(conn, len(mine) - per_client, lambda c: c.client_host == conn.client_host)
        if total > idle_cap:
            self._close_oldest(conn, total - idle_cap, lambda c: True)

    def _close_oldest(self, keep: HeaderDeadlineProtocol, count: int, match) -> None:
        victims = [c for c in self.idle if c is not keep and match(c)][:count]
        for victim in victims:
            self.close(victim)
            if not victim.transport.is_closing():
                victim.transport.close()


class HeaderDeadlineProtocol(H11Protocol):
    """:class:`H11Protocol` with a deadline for each request's headers (module docstring)."""

    header_timeout_s = HEADER_TIMEOUT_S
    per_client = PER_CLIENT
    max_connections = 1000  # set by ``serve`` from the settings

    def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
        super().connection_made(transport)
        self._timed_cycle = None
        self.client_host = self.client[0] if self.client else ""
        registry = self._registry()
        registry.open(self)
        idle_cap = self.max_connections - reserve_of(self.max_connections)
        registry.evict_for(self, self.per_client, idle_cap, len(self.connections))
        self._arm()

    def _registry(self) -> _Registry:
        registry = getattr(self.server_state, "subcal_registry", None)
        if registry is None:
            registry = self.server_state.subcal_registry = _Registry()
        return registry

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
            self._registry().idle.pop(self, None)  # busy: never evicted while its request runs

    def on_response_complete(self) -> None:
        self._timed_cycle = self.cycle
        super().on_response_complete()
        if not self.transport.is_closing():
            self._arm()  # the next request's headers are due within the deadline too
            self._registry().idle[self] = None  # idle again, the most recent

    def connection_lost(self, exc: Exception | None) -> None:
        self._disarm()
        self._registry().close(self)
        super().connection_lost(exc)

    def _header_timeout(self) -> None:
        self._header_deadline = None
        if not self.transport.is_closing():
            self.transport.close()
