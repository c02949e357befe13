"""Slow and idle clients, for the connection tests and the soak: each opens a real socket and misbehaves one way.

Kinds (:data:`KINDS`):

* ``idle``: connects and sends nothing;
* ``slow_headers``: a request line and one header, then one more header byte every ``trickle_s``;
* ``slow_body``: whole headers announcing a 1 MB body, then one body byte every ``trickle_s``;
* ``chunked``: a chunked body of one-byte chunks, one every ``trickle_s``, never ending;
* ``grpc_silent``: connects to the gRPC port and never sends the HTTP/2 preface.

Each attacker records when it connected, when the server closed it (EOF or reset) and the status line of
any answer, so a test or the soak can check that every one was closed within its deadline.  ``source``
binds the attacker's sockets to another loopback address (127.0.0.2, ...), so the service sees a second
client, as on a network.
"""

from __future__ import annotations

import asyncio
import time
from dataclasses import dataclass

KINDS = ("idle", "slow_headers", "slow_body", "chunked", "grpc_silent")
REQUEST_LINE = b"POST /grasps HTTP/1.1\r\nHost: grasp\r\n"
START = {
    "idle": b"",
    "slow_headers": REQUEST_LINE + b"X-Slow: ",
    "slow_body": REQUEST_LINE + b"Content-Type: image/jpeg\r\nContent-Length: 1000000\r\n\r\n",
    "chunked": REQUEST_LINE + b"Content-Type: image/jpeg\r\nTransfer-Encoding: chunked\r\n\r\n",
    "grpc_silent": b"",
}
TRICKLE = {"idle": b"", "slow_headers": b"a", "slow_body": b"\xff", "chunked": b"1\r\n\xff\r\n", "grpc_silent": b""}
READ_BYTES = 4096


@dataclass
class Outcome:
    """One attacker: times are ``time.monotonic()``; ``closed`` None when the server never closed it."""

    kind: str
    opened: float | None = None
    closed: float | None = None
    answer: str = ""  # the first line the server sent, e.g. "HTTP/1.1 408 Request Timeout"
    error: str = ""  # why it could not connect

    @property
    def held_s(self) -> float | None:
        return None if self.opened is None or self.closed is None else self.closed - self.opened


async def attack(kind: str, host: str, port: int, source: str | None = None, trickle_s: float = 0.5,
                 hold_s: float = 30.0) -> Outcome:
    """Open one connection of ``kind`` and keep misbehaving until the server closes it or ``hold_s`` passes."""
    if kind not in KINDS:
        raise ValueError(f"unknown attack {kind!r}; one of {KINDS}")
    out = Outcome(kind)
    try:
        reader, writer = await asyncio.open_connection(host, port,
                                                       local_addr=(source, 0) if source else None)
    except OSError as e:
        out.error = type(e).__name__
        return out
    out.opened = time.monotonic()
    end = out.opened + hold_s
    got = b""
    try:
        writer.write(START[kind])
        while time.monotonic() < end:
            try:
                data = await asyncio.wait_for(reader.read(READ_BYTES), trickle_s)
            except TimeoutError:
                if TRICKLE[kind]:
                    writer.write(TRICKLE[kind])
                    await writer.drain()
                continue
            if not data:
                out.closed = time.monotonic()
                break
            got += data
            if not out.answer and b"\r\n" in got and kind != "grpc_silent":
                out.answer = got.split(b"\r\n", 1)[0].decode(errors="replace")
    except OSError:  # reset, or a write to a socket the server closed
        out.closed = time.monotonic()
    finally:
        writer.close()
    return out


async def attacks(kind: str, n: int, host: str, port: int, sources: list[str] | None = None,
                  rate_per_s: float = 1000.0, **kwargs) -> list[Outcome]:
    """``n`` attackers of ``kind``, started at ``rate_per_s``, their sockets spread over ``sources``."""
    tasks = []
    for i in range(n):
        source = sources[i % len(sources)] if sources else None
        tasks.append(asyncio.create_task(attack(kind, host, port, source, **kwargs)))
        await asyncio.sleep(1.0 / rate_per_s)
    return list(await asyncio.gather(*tasks))


def summarise(outcomes: list[Outcome], deadline_s: float, slack_s: float = 1.0) -> dict:
    """What a wave of attackers met: connected, closed by the server, within ``deadline_s + slack_s``, answers."""
    opened = [o for o in outcomes if o.opened is not None]
    held = [o.held_s for o in opened if o.held_s is not None]
    answers: dict[str, int] = {}
    for o in opened:
        answers[o.answer or "(none)"] = answers.get(o.answer or "(none)", 0) + 1
    return {"attempted": len(outcomes), "connected": len(opened),
            "connect_errors": len(outcomes) - len(opened),
            "closed_by_server": len(held), "never_closed": len(opened) - len(held),
            "closed_within_deadline_plus_slack": sum(h <= deadline_s + slack_s for h in held),
            "max_held_s": round(max(held), 3) if held else None, "answers": answers}


def main(argv: list[str] | None = None) -> int:
    """One wave from its own process (the soak's attacker), its summary as JSON on stdout."""
    import argparse
    import json
    import resource

    p = argparse.ArgumentParser(description="Open slow or idle connections against the service.")
    p.add_argument("--kind", choices=KINDS, required=True)
    p.add_argument("--n", type=int, required=True, help="connections to attempt")
    p.add_argument("--port", type=int, required=True)
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument("--source", action="append", help="local address to bind (repeatable), e.g. 127.0.0.2")
    p.add_argument("--rate", type=float, default=1000.0, help="connections started per second")
    p.add_argument("--trickle-s", type=float, default=0.5)
    p.add_argument("--hold-s", type=float, default=30.0, help="give up on a connection the server keeps this long")
    p.add_argument("--deadline-s", type=float, default=10.0, help="the deadline the summary checks against")
    a = p.parse_args(argv)
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    resource.setrlimit(resource.RLIMIT_NOFILE, (hard, hard))  # the attacker holds thousands of sockets
    outcomes = asyncio.run(attacks(a.kind, a.n, a.host, a.port, a.source, a.rate, trickle_s=a.trickle_s,
                                   hold_s=a.hold_s))
    print(json.dumps({"kind": a.kind, **summarise(outcomes, a.deadline_s)}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
