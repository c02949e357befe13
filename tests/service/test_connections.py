"""Slow, idle and surplus clients against a real service under a low open-file limit (``service.connections``).

The service runs as a process with ``RLIMIT_NOFILE`` at :data:`FILE_LIMIT` (soft and hard), so the
budget is exercised; attackers come from other loopback addresses (127.0.0.2, ...) as a second client
would, while a legitimate client on 127.0.0.1 is measured throughout.  Deadlines are short (1 s) so
the tests are quick; the defaults are 10 s.
"""

from __future__ import annotations

import asyncio
import contextlib
import importlib.util
import re
import socket
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import grpc
import httpx
import pytest
from prometheus_client.parser import text_string_to_metric_families
from service_testlib import ServiceProcess, camera_frame, encode, wait_ready, wait_until, wait_until_async

from grasp_rpc.v1 import grasp_pb2, grasp_pb2_grpc

REPO = Path(__file__).resolve().parents[2]
_spec = importlib.util.spec_from_file_location("attacks", REPO / "loadtest" / "attacks.py")
assert _spec is not None and _spec.loader is not None
attacks = importlib.util.module_from_spec(_spec)
sys.modules["attacks"] = attacks  # dataclasses look their module up there
_spec.loader.exec_module(attacks)

FILE_LIMIT = 256
FD_RESERVE = 64
GRPC_CONNECTIONS = 16
HTTP_BUDGET = FILE_LIMIT - FD_RESERVE - GRPC_CONNECTIONS  # what service.descriptors.budget_for gives
PEER_CAP = HTTP_BUDGET // 2  # peer_connection_share 0.5
DEADLINE_S = 1.0  # header_timeout_s and body_timeout_s here
PATIENT_DEADLINE_S = 10.0
FLOOD_HOLD_S = 5.0  # the flood's attackers hang up after this long (well inside the patient deadlines)
SLACK_S = 1.0  # the bound: closed within its deadline plus 1 s
GRPC_IDLE_MS = 1500
MAX_RPCS = 6
ATTACKERS = ["127.0.0.2", "127.0.0.3", "127.0.0.4", "127.0.0.5"]
LEGIT_PERIOD_S = 0.05


@contextlib.contextmanager
def _running(models_dir: Path, deadline_s: float) -> Iterator[ServiceProcess]:
    """The service under :data:`FILE_LIMIT` descriptors with receipt deadlines of ``deadline_s``."""
    svc = ServiceProcess(
        models_dir, file_limit=FILE_LIMIT, GRASP_HEADER_TIMEOUT_S=str(deadline_s),
        GRASP_BODY_TIMEOUT_S=str(deadline_s), GRASP_FD_RESERVE=str(FD_RESERVE),
        GRASP_GRPC_MAX_CONNECTIONS=str(GRPC_CONNECTIONS), GRASP_GRPC_MAX_CONNECTION_IDLE_MS=str(GRPC_IDLE_MS),
        GRASP_GRPC_STREAM_WRITE_TIMEOUT_S=str(deadline_s), GRASP_GRPC_MAX_CONCURRENT_RPCS=str(MAX_RPCS))
    try:
        svc.wait_for(f"up to {HTTP_BUDGET} HTTP and {GRPC_CONNECTIONS} gRPC connections")
        wait_ready(svc.url, lambda: svc.proc.poll() is None)
        yield svc
    finally:
        svc.kill()


@pytest.fixture(scope="module")
def limited(models_dir: Path) -> Iterator[ServiceProcess]:
    """Deadlines of :data:`DEADLINE_S`: the tests of the deadlines themselves."""
    with _running(models_dir, DEADLINE_S) as svc:
        yield svc


@pytest.fixture(scope="module")
def patient(models_dir: Path) -> Iterator[ServiceProcess]:
    """The default deadlines (10 s): a flood fills the budget however slowly this machine opens the sockets."""
    with _running(models_dir, PATIENT_DEADLINE_S) as svc:
        yield svc


def _port(url: str) -> int:
    return int(url.rsplit(":", 1)[1])


def _metric(url: str, name: str, **labels: str) -> float:
    with httpx.Client() as c:
        text = c.get(f"{url}/metrics").text
    for family in text_string_to_metric_families(text):
        for s in family.samples:
            if s.name == name and all(s.labels.get(k) == v for k, v in labels.items()):
                return s.value
    return 0.0


@dataclass
class Legit:
    """A well-behaved client on 127.0.0.1 posting a frame every :data:`LEGIT_PERIOD_S` on a new connection."""

    url: str
    outcomes: list[int | str] = field(default_factory=list)
    latencies_s: list[float] = field(default_factory=list)
    _stop: threading.Event = field(default_factory=threading.Event)

    def __post_init__(self) -> None:
        self._jpeg = encode(camera_frame())
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        while not self._stop.is_set():
            t0 = time.monotonic()
            try:
                with httpx.Client(timeout=10.0) as c:  # a new connection for each request
                    r = c.post(f"{self.url}/grasps", content=self._jpeg, headers={"Content-Type": "image/jpeg"})
                self.outcomes.append(r.status_code)
            except httpx.HTTPError as e:
                self.outcomes.append(type(e).__name__)
            self.latencies_s.append(time.monotonic() - t0)
            self._stop.wait(LEGIT_PERIOD_S)

    def __enter__(self) -> Legit:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(30)


def _run_attacks(kind: str, n: int, port: int, **kwargs) -> list:
    return asyncio.run(attacks.attacks(kind, n, "127.0.0.1", port, sources=ATTACKERS, **kwargs))


@pytest.mark.slow
@pytest.mark.parametrize(("kind", "reason"), [("idle", "header_timeout"), ("slow_headers", "header_timeout"),
                                              ("slow_body", "body_timeout"), ("chunked", "body_timeout")])
def test_a_request_that_does_not_arrive_in_time_is_answered_408_and_closed(limited, kind, reason):
    def abandoned() -> tuple[float, float]:  # (never reached the app, reached it), requests whose client left
        return tuple(_metric(limited.url, "grasp_request_duration_seconds_count", protocol="http", route=route,
                             status="499") for route in ("body_not_received", "/grasps"))

    before = _metric(limited.url, "grasp_connections_closed_total", protocol="http", reason=reason)
    abandoned_before = abandoned()
    with Legit(limited.url) as legit:
        outcomes = _run_attacks(kind, 20, _port(limited.url), trickle_s=0.2, hold_s=DEADLINE_S + 4 * SLACK_S)
    assert all(o.closed is not None for o in outcomes), [o for o in outcomes if o.closed is None]
    assert max(o.held_s for o in outcomes) <= DEADLINE_S + SLACK_S
    assert {o.answer for o in outcomes} == {"HTTP/1.1 408 Request Timeout"}
    after = _metric(limited.url, "grasp_connections_closed_total", protocol="http", reason=reason)
    assert after - before == 20
    assert legit.outcomes and set(legit.outcomes) == {200}
    # a body that never came never reached the app's routes (service.http_app._BodyFirst)
    never, reached = (a - b for a, b in zip(abandoned(), abandoned_before, strict=True))
    assert (never, reached) == ((20.0, 0.0) if reason == "body_timeout" else (0.0, 0.0))


@pytest.mark.slow
def test_closing_is_logged_once_per_burst_not_once_per_socket(limited):
    seen = len(limited.log)
    _run_attacks("idle", 30, _port(limited.url), hold_s=DEADLINE_S + 2 * SLACK_S)
    time.sleep(0.5)
    while not limited.lines.empty():
        limited.log.append(limited.lines.get())
    lines = [line for line in limited.log[seen:] if "service.connections" in line]
    assert 1 <= len(lines) <= 2, lines  # the burst's first line (and a summary if an interval just ended)


@pytest.mark.slow
def test_a_flood_beyond_the_budget_is_shed_while_legit_clients_are_served(patient):
    port = _port(patient.url)
    shed_before = _metric(patient.url, "grasp_connections_closed_total", protocol="http", reason="shed")
    opened: list[float] = []
    stop = threading.Event()

    def sample() -> None:
        while not stop.is_set():
            opened.append(_metric(patient.url, "grasp_open_connections", protocol="http"))
            stop.wait(0.1)

    sampler = threading.Thread(target=sample, daemon=True)
    with Legit(patient.url) as legit:
        sampler.start()
        outcomes = _run_attacks("slow_headers", 5 * HTTP_BUDGET, port, rate_per_s=2000, trickle_s=0.3,
                                hold_s=FLOOD_HOLD_S)
        stop.set()
        sampler.join()
    shed = _metric(patient.url, "grasp_connections_closed_total", protocol="http", reason="shed") - shed_before
    # The deadlines (10 s) outlast the attackers (5 s): whatever the server closed, it shed to make room.
    closed_by_server = sum(o.closed is not None for o in outcomes)
    assert closed_by_server >= HTTP_BUDGET and shed >= closed_by_server
    assert max(opened) <= HTTP_BUDGET
    assert legit.outcomes and set(legit.outcomes) == {200}, legit.outcomes


@pytest.mark.slow
def test_one_address_holds_at_most_its_share(patient):
    async def hold() -> float:
        tasks = [asyncio.create_task(attacks.attack("idle", "127.0.0.1", _port(patient.url), "127.0.0.2",
                                                    hold_s=FLOOD_HOLD_S)) for _ in range(PEER_CAP + 20)]
        await wait_until_async(lambda: sum(t.done() for t in tasks) >= 20, "the share's overflow shed")
        held = _metric(patient.url, "grasp_open_connections", protocol="http")
        await asyncio.gather(*tasks)
        return held

    held = asyncio.run(hold())
    assert held <= PEER_CAP + 1  # the attacker's share, and the scrape's own connection


def _answer(s: socket.socket) -> bytes:
    """One whole HTTP response from ``s`` (headers and a Content-Length body)."""
    data = b""
    while b"\r\n\r\n" not in data:
        chunk = s.recv(65536)
        if not chunk:
            return data
        data += chunk
    head, body = data.split(b"\r\n\r\n", 1)
    length = int(re.search(rb"content-length: (\d+)", head.lower()).group(1))
    while len(body) < length:
        body += s.recv(65536)
    return head + b"\r\n\r\n" + body


def _get(port: int, source: str = "", sock: socket.socket | None = None) -> tuple[bytes, socket.socket]:
    """A whole GET on ``sock`` or a new connection from ``source``: its answer and the connection."""
    s = sock or socket.create_connection(("127.0.0.1", port), source_address=(source, 0))
    s.settimeout(5.0)
    s.sendall(b"GET /v2/health/live HTTP/1.1\r\nHost: grasp\r\n\r\n")
    return _answer(s), s


@pytest.mark.slow
def test_over_the_budget_with_none_to_shed_a_new_connection_gets_503_and_the_held_ones_are_served(limited):
    port = _port(limited.url)
    # Connections that have each sent a whole request and read its answer: none can be shed.
    held = [_get(port, ATTACKERS[i % 2]) for i in range(HTTP_BUDGET)]
    try:
        assert all(answer.startswith(b"HTTP/1.1 200") for answer, _ in held)
        refused = [_get(port, ATTACKERS[2])[0] for _ in range(20)]
        capped = _get(port, ATTACKERS[0])[0]  # its address already holds its share
        served = [_get(port, sock=s)[0] for _, s in held[:20]]  # 0 resets within the budget
    finally:
        for _, s in held:
            s.close()
    for answer in [*refused, capped]:
        head, body = answer.split(b"\r\n\r\n", 1)
        assert head.startswith(b"HTTP/1.1 503") and b"retry-after: 1" in head.lower()
        assert b'"code": "too_many_connections"' in body
    assert all(a.startswith(b"HTTP/1.1 200") for a in served), served
    assert _metric(limited.url, "grasp_connections_closed_total", protocol="http", reason="over_budget") >= 20
    assert _metric(limited.url, "grasp_connections_closed_total", protocol="http", reason="peer_cap") >= 1


# ---------------------------------------------------------------- gRPC


def _grpc_port(svc: ServiceProcess) -> int:
    return int(svc.grpc_target.rsplit(":", 1)[1])


@pytest.mark.slow
def test_a_grpc_connection_that_never_sends_the_preface_is_closed_at_the_handshake_deadline(limited):
    outcomes = _run_attacks("grpc_silent", 10, _grpc_port(limited), hold_s=DEADLINE_S + 4 * SLACK_S)
    assert all(o.closed is not None for o in outcomes)
    assert max(o.held_s for o in outcomes) <= DEADLINE_S + SLACK_S


@pytest.mark.slow
def test_an_idle_grpc_connection_gets_goaway(limited):
    with grpc.insecure_channel(limited.grpc_target) as channel:
        grpc.channel_ready_future(channel).result(timeout=10)
        states: list[grpc.ChannelConnectivity] = []
        channel.subscribe(states.append)
        wait_until(lambda: grpc.ChannelConnectivity.IDLE in states, "the idle GOAWAY",
                   timeout_s=GRPC_IDLE_MS / 1000 + 2 * SLACK_S)


def _frames(n: int) -> Iterator[grasp_pb2.Frame]:
    jpeg = encode(camera_frame())
    for i in range(n):
        yield grasp_pb2.Frame(frame_id=i, image=jpeg)
        time.sleep(1 / 40)


@pytest.mark.slow
def test_the_40_fps_stream_loses_no_frame_to_errors_while_both_ports_are_attacked(limited):
    results: list[grasp_pb2.GraspResult] = []

    def stream() -> None:
        with grpc.insecure_channel(limited.grpc_target) as channel:
            results.extend(grasp_pb2_grpc.GraspDetectorStub(channel).DetectStream(_frames(160)))

    streamer = threading.Thread(target=stream)
    streamer.start()
    time.sleep(0.5)

    async def both() -> None:
        await asyncio.gather(
            attacks.attacks("slow_headers", 3 * HTTP_BUDGET, "127.0.0.1", _port(limited.url), ATTACKERS,
                            rate_per_s=1000, hold_s=DEADLINE_S + SLACK_S),
            attacks.attacks("grpc_silent", 3 * GRPC_CONNECTIONS, "127.0.0.1", _grpc_port(limited), ATTACKERS,
                            rate_per_s=100, hold_s=DEADLINE_S + SLACK_S))

    asyncio.run(both())
    streamer.join(60)
    # Every frame is answered or, when a newer one came first, dropped by the stream's latest-frame policy:
    # none is lost to an error.
    assert not [r for r in results if r.error.code]
    assert len(results) + results[-1].dropped_before == 160


@pytest.mark.slow
def test_a_stream_whose_client_stops_reading_is_ended(limited):
    before = _metric(limited.url, "grasp_connections_closed_total", protocol="grpc", reason="stalled_reader")
    # A small receive window, so the server's writes block soon after the client stops reading.
    options = [("grpc.http2.bdp_probe", 0), ("grpc.http2.lookahead_bytes", 1024)]

    async def stall() -> None:
        async with grpc.aio.insecure_channel(limited.grpc_target, options=options) as channel:
            call = grasp_pb2_grpc.GraspDetectorStub(channel).DetectStream()
            with pytest.raises(grpc.aio.AioRpcError):  # the stream ends under the writer
                for frame in _frames(400):
                    await asyncio.wait_for(call.write(frame), 5.0)
                    await asyncio.sleep(0)

    asyncio.run(stall())
    after = _metric(limited.url, "grasp_connections_closed_total", protocol="grpc", reason="stalled_reader")
    assert after == before + 1


@pytest.mark.slow
def test_calls_beyond_the_concurrent_limit_get_resource_exhausted(limited):
    async def crowd() -> grpc.StatusCode:
        async with grpc.aio.insecure_channel(limited.grpc_target) as channel:
            stub = grasp_pb2_grpc.GraspDetectorStub(channel)
            open_calls = [stub.DetectStream() for _ in range(MAX_RPCS)]
            for call in open_calls:
                await call.wait_for_connection()
            try:
                await stub.Detect(grasp_pb2.Frame(image=encode(camera_frame())), timeout=5.0)
            except grpc.aio.AioRpcError as e:
                return e.code()
            finally:
                for call in open_calls:
                    call.cancel()
            return grpc.StatusCode.OK

    assert asyncio.run(crowd()) is grpc.StatusCode.RESOURCE_EXHAUSTED


def test_the_budget_is_logged_once_at_start(limited):
    found = [line for line in limited.log if re.search(r"connections: open-file limit \d+", line)]
    assert len(found) == 1 and f"open-file limit {FILE_LIMIT}" in found[0]
