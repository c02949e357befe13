"""A minimal HTTP/1.1 keep-alive client for the load generators: POST a body, read the response.

httpx costs about 3 ms of CPU per request on this machine, a fifth of the server's own cost, on the
same two cores; in an open-loop run at 200 requests/s it fell a second behind its send schedule.
This client does only what a benchmark needs (Content-Length bodies, keep-alive, optional TLS and
fixed extra headers such as ``Authorization``, no redirects, no chunked encoding), like ``wrk`` does,
so the load generator stays out of the figures.

:class:`Backoff` is the load generators' answer to ``429 Too Many Requests``: wait what the server's
``Retry-After`` asks (at least a capped exponential step, plus jitter so clients do not all come back at
once), never more than ``cap_s``.
"""

from __future__ import annotations

import asyncio
import random
import ssl
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from email.utils import parsedate_to_datetime
from urllib.parse import urlsplit

HEADER_END = b"\r\n\r\n"
MAX_HEADER_BYTES = 64 * 1024
TOO_MANY_REQUESTS = 429
BACKOFF_BASE_S = 0.05  # first wait after a 429 without Retry-After
BACKOFF_CAP_S = 5.0  # no wait is longer, whatever Retry-After says
BACKOFF_JITTER = 0.2  # each wait is stretched by up to this fraction, at random


def retry_after_s(value: str | None, now: float | None = None) -> float | None:
    """Seconds a ``Retry-After`` value asks for (delta-seconds or an HTTP-date); None when absent or unreadable."""
    if value is None or not value.strip():
        return None
    value = value.strip()
    try:
        return max(0.0, float(value))
    except ValueError:
        pass
    try:
        when = parsedate_to_datetime(value).timestamp()
    except (TypeError, ValueError):
        return None
    return max(0.0, when - (time.time() if now is None else now))


@dataclass
class Backoff:
    """Waits of one client after consecutive 429s: ``Retry-After`` honoured, at least ``base_s * 2**n``,
    stretched by up to ``jitter``, capped at ``cap_s``.  Any other answer resets it (no wait)."""

    base_s: float = BACKOFF_BASE_S
    cap_s: float = BACKOFF_CAP_S
    jitter: float = BACKOFF_JITTER
    rng: random.Random = field(default_factory=random.Random)
    failures: int = 0

    def after(self, status: int | None, retry_after: str | None = None) -> float:
        """Seconds to wait before this client's next request, given the last answer's status (None: no
        answer) and its ``Retry-After`` header."""
        if status != TOO_MANY_REQUESTS:
            self.failures = 0
            return 0.0
        step = self.base_s * 2 ** self.failures
        self.failures += 1
        wait = max(step, retry_after_s(retry_after) or 0.0) * (1 + self.rng.uniform(0, self.jitter))
        return min(self.cap_s, wait)


class ProtocolError(Exception):
    """The server's answer is not an HTTP/1.1 response this client can read."""


class _StaleConnection(Exception):
    """The connection ended before any byte of the answer (a kept-alive one the server closed)."""


@dataclass
class Response:
    status: int
    headers: dict[str, str]
    body: bytes


class _Connection:
    def __init__(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        self.reader, self.writer = reader, writer

    async def request(self, head: bytes, body: bytes) -> tuple[Response, bool]:
        """One request; returns the response and whether the connection may be reused."""
        self.writer.write(head + body)
        raw = await self.reader.readuntil(HEADER_END)
        lines = raw[: -len(HEADER_END)].decode("latin-1").split("\r\n")
        parts = lines[0].split(" ", 2)
        if len(parts) < 2 or not parts[0].startswith("HTTP/1.") or not parts[1].isdigit():
            raise ProtocolError(f"bad status line {lines[0]!r}")
        headers = {}
        for line in lines[1:]:
            name, _, value = line.partition(":")
            headers[name.strip().lower()] = value.strip()
        if "content-length" not in headers:
            raise ProtocolError("response without Content-Length")
        payload = await self.reader.readexactly(int(headers["content-length"]))
        return Response(int(parts[1]), headers, payload), headers.get("connection", "").lower() != "close"

    def close(self) -> None:
        self.writer.close()


class Client:
    """POSTs to one ``http://host:port`` (or ``https://`` with ``ssl_context``) over up to
    ``max_connections`` reused connections, each request with the fixed ``headers``."""

    def __init__(self, base_url: str, max_connections: int, ssl_context: ssl.SSLContext | None = None,
                 headers: Mapping[str, str] | None = None) -> None:
        url = urlsplit(base_url)
        if url.scheme not in ("http", "https") or not url.hostname or (url.scheme == "https") != (
                ssl_context is not None):
            raise ValueError(f"expected http://host:port, or https://host:port with an SSL context, got {base_url!r}")
        self.host, self.port = url.hostname, url.port or (443 if ssl_context else 80)
        self._ssl = ssl_context
        self._extra = "".join(f"{k}: {v}\r\n" for k, v in (headers or {}).items())
        self._idle: list[_Connection] = []
        self._slots = asyncio.Semaphore(max_connections)

    async def post(self, path: str, body: bytes, content_type: str, timeout_s: float = 60.0) -> Response:
        """POST ``body``; raises OSError, ProtocolError or TimeoutError on failure.

        A kept-alive connection the server closed while idle fails before any byte of the answer
        arrives; that request is sent once more on a new connection, as browsers and httpx do.
        """
        head = (f"POST {path} HTTP/1.1\r\nHost: {self.host}:{self.port}\r\nContent-Type: {content_type}\r\n"
                f"Content-Length: {len(body)}\r\n{self._extra}\r\n").encode("latin-1")
        async with self._slots:
            async with asyncio.timeout(timeout_s):
                while self._idle:
                    conn = self._idle.pop()
                    try:
                        return await self._exchange(conn, head, body)
                    except _StaleConnection:
                        continue
                conn = _Connection(*await asyncio.open_connection(self.host, self.port, limit=MAX_HEADER_BYTES,
                                                                  ssl=self._ssl))
                try:
                    return await self._exchange(conn, head, body)
                except _StaleConnection as e:
                    raise ProtocolError(f"the server closed the connection without answering: {e}") from None

    async def _exchange(self, conn: _Connection, head: bytes, body: bytes) -> Response:
        try:
            response, reusable = await conn.request(head, body)
        except BaseException as e:
            conn.close()
            if isinstance(e, ConnectionResetError | BrokenPipeError) or (
                    isinstance(e, asyncio.IncompleteReadError) and not e.partial):
                raise _StaleConnection(str(e)) from None
            if isinstance(e, asyncio.IncompleteReadError | asyncio.LimitOverrunError):
                raise ProtocolError(f"connection ended mid-response: {e}") from None
            raise
        if reusable:
            self._idle.append(conn)
        else:
            conn.close()
        return response

    async def aclose(self) -> None:
        for conn in self._idle:
            conn.close()
        self._idle.clear()
