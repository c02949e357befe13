"""loadtest/rawhttp.py, the benchmark's lean HTTP client: against the real service and against broken servers."""

from __future__ import annotations

import asyncio
import importlib.util
import json
import random
import sys

import httpx
import pytest
from ops_testlib import REPO, ServiceProcess, camera_jpeg

_spec = importlib.util.spec_from_file_location("rawhttp", REPO / "loadtest" / "rawhttp.py")
assert _spec is not None and _spec.loader is not None
rawhttp = importlib.util.module_from_spec(_spec)
sys.modules["rawhttp"] = rawhttp  # dataclasses look their module up there
_spec.loader.exec_module(rawhttp)


def test_same_answer_as_httpx_and_connections_are_reused(ops_service: ServiceProcess):
    image = camera_jpeg(seed=3)
    want = httpx.post(f"{ops_service.url}/grasps", content=image, headers={"Content-Type": "image/jpeg"},
                      timeout=60).json()

    async def scenario() -> tuple[list, int, list]:
        client = rawhttp.Client(ops_service.url, max_connections=2)
        try:
            answers = [await client.post("/grasps", image, "image/jpeg") for _ in range(3)]
            idle = len(client._idle)
            bad = await client.post("/grasps", b"hello", "text/plain")
            after = await client.post("/grasps", image, "image/jpeg")  # the error left the connection usable
            return answers, idle, [bad, after]
        finally:
            await client.aclose()

    answers, idle, (bad, after) = asyncio.run(scenario())
    assert [a.status for a in answers] == [200, 200, 200] and idle == 1  # three sequential posts, one connection
    for a in answers:
        got = json.loads(a.body)
        assert len(got["grasps"]) == len(want["grasps"]) > 0
        for g, w in zip(got["grasps"], want["grasps"], strict=True):
            assert g["center"] == pytest.approx(w["center"]) and g["score"] == pytest.approx(w["score"])
    assert bad.status == 415 and "text/plain" in json.loads(bad.body)["error"]["message"]
    assert after.status == 200


async def _serve_once(reply: bytes) -> tuple[asyncio.Server, str]:
    async def handle(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        await reader.readuntil(b"\r\n\r\n")
        writer.write(reply)
        await writer.drain()
        writer.close()

    server = await asyncio.start_server(handle, "127.0.0.1", 0)
    return server, f"http://127.0.0.1:{server.sockets[0].getsockname()[1]}"


@pytest.mark.parametrize(("reply", "words"), [
    (b"SSH-2.0-OpenSSH\r\n\r\n", "bad status line"),
    (b"HTTP/1.1 200 OK\r\nContent-Type: text/plain\r\n\r\nhi", "without Content-Length"),
    (b"HTTP/1.1 200 OK\r\nContent-Length: 100\r\n\r\nshort", "mid-response"),
])
def test_a_broken_server_is_a_protocol_error(reply, words):
    async def scenario() -> str:
        server, url = await _serve_once(reply)
        async with server:
            client = rawhttp.Client(url, max_connections=1)
            with pytest.raises(rawhttp.ProtocolError) as e:
                await client.post("/grasps", b"x", "image/jpeg", timeout_s=10)
            return str(e.value)

    assert words in asyncio.run(scenario())


def test_only_plain_http_urls():
    with pytest.raises(ValueError, match="http://host:port"):
        rawhttp.Client("https://example.org", 1)


def test_a_kept_alive_connection_closed_by_the_server_is_retried_once_on_a_new_one():
    ok = b"HTTP/1.1 200 OK\r\nContent-Length: 2\r\n\r\nok"
    connections = []

    async def handle(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        connections.append(writer)
        await reader.readuntil(b"\r\n\r\n")
        writer.write(ok)  # keep-alive by HTTP/1.1 default, then closed anyway (an idle timeout)
        await writer.drain()
        writer.close()

    async def scenario() -> list[int]:
        server = await asyncio.start_server(handle, "127.0.0.1", 0)
        async with server:
            client = rawhttp.Client(f"http://127.0.0.1:{server.sockets[0].getsockname()[1]}", 1)
            first = await client.post("/grasps", b"x", "image/jpeg", timeout_s=10)
            await asyncio.sleep(0.2)  # the close reaches the client's idle connection
            second = await client.post("/grasps", b"x", "image/jpeg", timeout_s=10)
            await client.aclose()
            return [first.status, second.status]

    assert asyncio.run(scenario()) == [200, 200] and len(connections) == 2


def test_a_new_connection_closed_without_an_answer_is_an_error():
    async def scenario() -> str:
        async def handle(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
            writer.close()

        server = await asyncio.start_server(handle, "127.0.0.1", 0)
        async with server:
            client = rawhttp.Client(f"http://127.0.0.1:{server.sockets[0].getsockname()[1]}", 1)
            with pytest.raises(rawhttp.ProtocolError) as e:
                await client.post("/grasps", b"x", "image/jpeg", timeout_s=10)
            return str(e.value)

    assert "without answering" in asyncio.run(scenario())


@pytest.mark.parametrize(("value", "seconds"), [
    ("2", 2.0), (" 0 ", 0.0), ("-3", 0.0), ("1.5", 1.5), (None, None), ("", None), ("soon", None),
    ("Thu, 01 Jan 2026 00:00:10 GMT", 10.0),  # an HTTP-date, 10 s after "now" below
])
def test_retry_after_values(value, seconds):
    now = 1767225600.0  # 2026-01-01T00:00:00Z
    assert rawhttp.retry_after_s(value, now=now) == seconds


def test_backoff_honours_retry_after_grows_and_is_capped():
    b = rawhttp.Backoff(base_s=0.05, cap_s=5.0, jitter=0.2, rng=random.Random(0))
    assert b.after(200) == 0.0
    first = b.after(429, "1")
    assert 1.0 <= first <= 1.2  # the server's Retry-After, stretched by at most the jitter
    steps = [b.after(429) for _ in range(4)]  # no Retry-After: the exponential step from 0.05 s
    for n, wait in enumerate(steps, start=1):
        assert 0.05 * 2**n <= wait <= 0.05 * 2**n * 1.2
    assert b.after(429, "3600") == 5.0  # capped
    assert max(b.after(429) for _ in range(20)) == 5.0
    assert b.after(None) == 0.0 and b.failures == 0  # any other answer resets it
    assert 0.05 <= b.after(429) <= 0.06
