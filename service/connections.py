"""The HTTP connection budget and the deadlines for receiving a request.

A connection is *receiving* from the moment it opens (or a kept-alive one sends the first byte of its
next request) until its request has fully arrived; then the app has it, and after the response it is
*kept alive* until uvicorn's own ``timeout_keep_alive`` closes it.  While receiving it has deadlines:

* the headers within ``header_timeout_s`` of the start (nginx's ``client_header_timeout``);
* the body within ``body_timeout_s`` of the headers plus its bytes at ``body_min_rate_bytes_s``
  (a trickle of a few bytes a second, chunked or not, falls behind and is closed).

A connection that misses one gets ``408`` (when nothing was answered yet) and is closed.  The
:class:`ConnectionGuard` holds every open connection against a budget below the process's file limit
(``service.descriptors``).  At the budget, a new connection takes the place of the oldest one still
receiving; only when every held connection has sent a whole request does the new one get ``503`` with
``Retry-After`` (:data:`service.errors.ErrorKind.TOO_MANY_CONNECTIONS`).  One client address may hold
at most ``peer_cap`` of the budget, by the same rule within that address, except the exempt networks
(a NAT gateway or an ingress that many clients share).

Closing is counted in ``grasp_connections_closed_total`` (by :class:`service.metrics.CloseReason`) and logged once
per burst (:class:`BurstLog`).
"""

from __future__ import annotations

import asyncio
import collections
import ipaddress
import json
import logging
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from enum import Enum

from uvicorn.protocols.http.httptools_impl import HttpToolsProtocol

from service.errors import ErrorKind, ServiceError
from service.metrics import CloseReason, Metrics

PROTOCOL = "http"
BURST_LOG_INTERVAL_S = 10.0  # at most one summary line per this long while closing goes on
RECHECK_S = 0.5  # while the server itself has paused reading, a late receipt is looked at again this often
REFUSAL_WAIT_S = 1.0  # a refused connection's headers are awaited this long, so the 503 is read, not reset
MAX_REFUSAL_HEADER_BYTES = 64 * 1024
HEADER_END = b"\r\n\r\n"
RETRY_AFTER_S = 1
HTTP_REASONS = {408: "Request Timeout", 503: "Service Unavailable"}

log = logging.getLogger("service.connections")


class Phase(Enum):
    HEADERS = "headers"
    BODY = "body"
    APP = "app"  # the whole request arrived
    KEPT_ALIVE = "kept_alive"


RECEIVING = frozenset({Phase.HEADERS, Phase.BODY})


@dataclass(frozen=True)
class ReceiptLimits:
    """How long a request may take to arrive (``Settings.header_timeout_s`` and the body's two)."""

    header_timeout_s: float
    body_timeout_s: float
    body_min_rate_bytes_s: int

    def body_deadline(self, headers_at: float, body_bytes: int) -> float:
        return headers_at + self.body_timeout_s + body_bytes / self.body_min_rate_bytes_s


class BurstLog:
    """One warning when the service starts closing connections, then a summary per interval while it goes on."""

    def __init__(self, loop: asyncio.AbstractEventLoop, interval_s: float = BURST_LOG_INTERVAL_S) -> None:
        self._loop = loop
        self._interval_s = interval_s
        self._counts: collections.Counter[str] = collections.Counter()
        self._peers: collections.Counter[str] = collections.Counter()
        self._flush: asyncio.TimerHandle | None = None

    def note(self, reason: CloseReason, peer: str) -> None:
        if self._flush is None:  # the first of a burst is logged at once
            log.warning("closing connection from %s: %s (more are summarised every %.0f s)", peer, reason.value,
                        self._interval_s)
            self._flush = self._loop.call_later(self._interval_s, self._summarise)
            return
        self._counts[reason.value] += 1
        self._peers[peer] += 1

    def _summarise(self) -> None:
        if not self._counts:
            self._flush = None  # quiet for an interval: the next close starts a new burst
            return
        reasons = ", ".join(f"{n} {r}" for r, n in self._counts.most_common())
        peers = ", ".join(f"{p} x{n}" for p, n in self._peers.most_common(3))
        log.warning("closed %d more connection(s) in %.0f s: %s (from %s)", sum(self._counts.values()),
                    self._interval_s, reasons, peers)
        self._counts.clear()
        self._peers.clear()
        self._flush = self._loop.call_later(self._interval_s, self._summarise)

    def close(self) -> None:
        if self._flush is not None:
            self._flush.cancel()


def raw_error(kind: ErrorKind, message: str, retry_after_s: int | None = None) -> bytes:
    """A whole ``Connection: close`` HTTP/1.1 error response, the JSON body and headers from the one table."""
    err = ServiceError(kind, message, retry_after_s=retry_after_s)
    body = json.dumps(err.to_json()).encode()
    headers = {"content-type": "application/json", "content-length": str(len(body)), "connection": "close",
               **err.http_headers()}
    status = err.http_status
    head = f"HTTP/1.1 {status} {HTTP_REASONS.get(status, '')}\r\n" + "".join(f"{k}: {v}\r\n" for k, v in
                                                                             headers.items())
    return head.encode() + b"\r\n" + body


class ConnectionGuard:
    """Every open HTTP connection against the budget, the receiving ones oldest first."""

    def __init__(self, budget: int, peer_cap: int, exempt: Iterable[str], limits: ReceiptLimits,
                 metrics: Metrics) -> None:
        self.budget = budget
        self.peer_cap = peer_cap
        self.limits = limits
        self._exempt = [ipaddress.ip_network(n, strict=False) for n in exempt]
        self._metrics = metrics
        self._open: set[GuardedProtocol] = set()
        self._receiving: dict[GuardedProtocol, None] = {}  # insertion order: oldest receipt first
        self._per_peer: collections.Counter[str] = collections.Counter()
        self._burst: BurstLog | None = None
        metrics.connection_budget.labels(PROTOCOL).set(budget)
        metrics.open_connections.labels(PROTOCOL).set_function(lambda: len(self._open))

    def __len__(self) -> int:
        return len(self._open)

    def protocol_factory(self) -> Callable[..., GuardedProtocol]:
        """The ``http`` protocol class to give ``uvicorn.Config``."""
        guard = self

        def factory(*args, **kwargs) -> GuardedProtocol:
            return GuardedProtocol(*args, guard=guard, **kwargs)

        return factory

    def _capped(self, peer: str) -> bool:
        if self.peer_cap >= self.budget:
            return False
        try:
            address = ipaddress.ip_address(peer)
        except ValueError:  # a Unix socket or an unknown peer: no address to cap
            return False
        return not any(address in net for net in self._exempt)

    def _oldest_receiving(self, peer: str | None = None) -> GuardedProtocol | None:
        return next((c for c in self._receiving if peer is None or c.peer == peer), None)

    def admit(self, conn: GuardedProtocol) -> bool:
        """Hold ``conn``, shedding the oldest receiving connection to make room; False: refuse it (503)."""
        if self._capped(conn.peer) and self._per_peer[conn.peer] >= self.peer_cap:
            victim = self._oldest_receiving(conn.peer)
            if victim is None:
                self.count(CloseReason.PEER_CAP, conn.peer)
                return False
            victim.close_for(CloseReason.SHED)
        if len(self._open) >= self.budget:
            victim = self._oldest_receiving()
            if victim is None:
                self.count(CloseReason.OVER_BUDGET, conn.peer)
                return False
            victim.close_for(CloseReason.SHED)
        self._open.add(conn)
        self._per_peer[conn.peer] += 1
        self._receiving[conn] = None
        return True

    def receiving(self, conn: GuardedProtocol) -> None:
        """A held connection began a new request: now the newest receiving one."""
        self._receiving.pop(conn, None)
        if conn in self._open:
            self._receiving[conn] = None

    def received(self, conn: GuardedProtocol) -> None:
        self._receiving.pop(conn, None)

    def release(self, conn: GuardedProtocol) -> None:
        """``conn`` is closed or closing: its place is free (idempotent)."""
        self._receiving.pop(conn, None)
        if conn in self._open:
            self._open.discard(conn)
            self._per_peer[conn.peer] -= 1
            if not self._per_peer[conn.peer]:
                del self._per_peer[conn.peer]

    def count(self, reason: CloseReason, peer: str) -> None:
        self._metrics.connections_closed.labels(PROTOCOL, reason.value).inc()
        if self._burst is None:
            self._burst = BurstLog(asyncio.get_running_loop())
        self._burst.note(reason, peer)

    def close(self) -> None:
        if self._burst is not None:
            self._burst.close()


class GuardedProtocol(HttpToolsProtocol):
    """uvicorn's httptools protocol, held by a :class:`ConnectionGuard` and bound by its receipt deadlines."""

    def __init__(self, *args, guard: ConnectionGuard, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.guard = guard
        self.peer = ""
        self.phase = Phase.HEADERS
        self._started = 0.0  # loop time the current receipt began (headers), then the headers arrived (body)
        self._body_bytes = 0
        self._timer: asyncio.TimerHandle | None = None
        self._refusal: bytearray | None = None  # set while a refused connection's headers are awaited

    # --- the connection ---
    def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
        super().connection_made(transport)
        self.peer = self.client[0] if self.client else ""
        if not self.guard.admit(self):
            self._refusal = bytearray()
            self._arm(self.loop.time() + REFUSAL_WAIT_S, self._refuse)
            return
        self._begin(self.loop.time())

    def connection_lost(self, exc: Exception | None) -> None:
        self._disarm()
        self.guard.release(self)
        super().connection_lost(exc)

    def data_received(self, data: bytes) -> None:
        if self._refusal is None:
            super().data_received(data)
            return
        self._refusal += data[:MAX_REFUSAL_HEADER_BYTES]
        if HEADER_END in self._refusal or len(self._refusal) >= MAX_REFUSAL_HEADER_BYTES:
            self._refuse()

    def close_for(self, reason: CloseReason) -> None:
        """Close this connection because of ``reason`` (a missed deadline answers 408 first)."""
        self._disarm()
        self.guard.release(self)
        self.guard.count(reason, self.peer)
        if self.transport.is_closing():
            return
        if reason in (CloseReason.HEADER_TIMEOUT, CloseReason.BODY_TIMEOUT) and not self._answered():
            what = "headers" if reason is CloseReason.HEADER_TIMEOUT else "body"
            self.transport.write(raw_error(ErrorKind.REQUEST_TIMEOUT, f"the request's {what} did not arrive "
                                           "in time"))
        self.transport.close()

    def _refuse(self) -> None:
        self._disarm()
        self._refusal = None
        if not self.transport.is_closing():
            self.transport.write(raw_error(ErrorKind.TOO_MANY_CONNECTIONS, "the server holds as many connections "
                                           "as it can; try again shortly", retry_after_s=RETRY_AFTER_S))
            self.transport.close()

    def _answered(self) -> bool:
        """Whether the request being received was already answered (an early 413, say)."""
        return self.phase is Phase.BODY and self.cycle is not None and self.cycle.response_started

    # --- the request's receipt ---
    def _begin(self, now: float) -> None:
        self.phase = Phase.HEADERS
        self._started = now
        self._body_bytes = 0
        self._arm(now + self.guard.limits.header_timeout_s, self._check)

    def on_message_begin(self) -> None:
        super().on_message_begin()
        if self.phase not in RECEIVING:  # the next request on a kept-alive (or pipelining) connection
            self.guard.receiving(self)
            self._begin(self.loop.time())

    def on_headers_complete(self) -> None:
        super().on_headers_complete()
        self.phase = Phase.BODY
        self._started = self.loop.time()
        self._arm(self.guard.limits.body_deadline(self._started, 0), self._check)

    def on_body(self, body: bytes) -> None:
        super().on_body(body)
        self._body_bytes += len(body)

    def on_message_complete(self) -> None:
        super().on_message_complete()
        self.phase = Phase.APP
        self._disarm()
        self.guard.received(self)

    def on_response_complete(self) -> None:
        super().on_response_complete()
        if self.phase is Phase.APP:
            self.phase = Phase.KEPT_ALIVE

    def _deadline(self) -> float:
        if self.phase is Phase.HEADERS:
            return self._started + self.guard.limits.header_timeout_s
        return self.guard.limits.body_deadline(self._started, self._body_bytes)

    def _check(self) -> None:
        self._timer = None
        if self.phase not in RECEIVING or self.transport.is_closing():
            return
        deadline = self._deadline()
        now = self.loop.time()
        if now < deadline:
            self._arm(deadline, self._check)
            return
        if self.flow.read_paused:  # not reading is the server's own doing (the app has not taken the body yet)
            self._arm(now + RECHECK_S, self._check)
            return
        self.close_for(CloseReason.HEADER_TIMEOUT if self.phase is Phase.HEADERS else CloseReason.BODY_TIMEOUT)

    def _arm(self, when: float, callback: Callable[[], None]) -> None:
        self._disarm()
        self._timer = self.loop.call_at(when, callback)

    def _disarm(self) -> None:
        if self._timer is not None:
            self._timer.cancel()
            self._timer = None
