"""loadtest/load.py, the command, against a real service: every phase kind, the JSON report and the PNG plot."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import pytest
from ops_testlib import REPO, ServiceProcess
from PIL import Image

LOAD = REPO / "loadtest" / "load.py"
RATE = 6.0
CONCURRENCY = 2
DURATION_S = 2.0
WARMUP_S = 0.5
RUN_TIMEOUT_S = 180
THROUGHPUT_TOLERANCE = 0.25  # loose on purpose: a shared 2-core machine


def run_load(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(LOAD), *args], capture_output=True, text=True, cwd=cwd,
                          timeout=RUN_TIMEOUT_S, check=False)


@pytest.fixture(scope="module")
def report(ops_service: ServiceProcess, tmp_path_factory: pytest.TempPathFactory) -> dict:
    out = tmp_path_factory.mktemp("load") / "report.json"
    done = run_load("--http", ops_service.url, "--grpc", ops_service.grpc_target, "--rates", f"{RATE:g}",
                    "--concurrency", str(CONCURRENCY), "--duration", str(DURATION_S), "--warmup", str(WARMUP_S),
                    "--out", str(out), cwd=out.parent)  # not the repository: it runs from any directory
    assert done.returncode == 0, done.stdout + done.stderr
    data = json.loads(out.read_text())
    data["_png"] = str(out.with_suffix(".png"))
    return data


def _phase(report: dict, protocol: str, mode: str) -> dict:
    (phase,) = [p for p in report["phases"] if p["protocol"] == protocol and p["mode"] == mode]
    return phase


def test_one_command_runs_every_protocol_and_mode(report: dict) -> None:
    assert sorted((p["protocol"], p["mode"]) for p in report["phases"]) == [
        ("grpc", "closed"), ("grpc", "open"), ("http", "closed"), ("http", "open")]
    assert {"multigrasp", "singlegrasp"} <= set(report["target"]["models"])
    assert report["frames"]["size"] == [640, 480] and report["frames"]["jpeg_bytes_mean"] > 0


@pytest.mark.parametrize("protocol", ["http", "grpc"])
def test_open_loop_sends_on_schedule_and_times_from_intended_send(report: dict, protocol: str) -> None:
    p = _phase(report, protocol, "open")
    # Constant arrivals at i / RATE; those intended in the warm-up are not counted.
    total = round(RATE * (WARMUP_S + DURATION_S))
    measured = sum(1 for i in range(total) if i / RATE >= WARMUP_S)
    assert p["outcomes"].get("ok", 0) == p["requests"], p["outcomes"]
    # Answered inside the window: more than nothing, at most everything the phase sent.
    assert 0 < p["throughput_per_s"] <= total / DURATION_S
    if protocol == "http":
        assert p["requests"] == measured
    else:  # a frame the server replaced by a newer one is counted as dropped, not timed
        dropped = p["frames"]["dropped"]
        assert measured - dropped <= p["requests"] <= measured
    lat = p["latency"]
    assert 0 < lat["p50_ms"] <= lat["p95_ms"] <= lat["p99_ms"] <= lat["max_ms"]
    assert p["client_send_lag"]["p50_ms"] >= 0


def test_grpc_stream_frames_add_up_with_the_server(report: dict) -> None:
    for mode in ("open", "closed"):
        p = _phase(report, "grpc", mode)
        f = p["frames"]
        assert f["sent"] == f["answered"] + f["dropped"] and not f["stream_errors"], f
        assert f["dropped"] == f["server_dropped_before"]
        server = p["server"]["grasp_stream_frames_total"]
        assert server["received"] == f["sent"] and server["processed"] == f["answered"], (server, f)
        assert server.get("dropped", 0) == f["dropped"]


@pytest.mark.parametrize("protocol", ["http", "grpc"])
def test_closed_loop_keeps_the_concurrency_busy(report: dict, protocol: str) -> None:
    p = _phase(report, protocol, "closed")
    assert p["load"] == CONCURRENCY and p["requests"] > 0 and p["outcomes"] == {"ok": p["requests"]}
    lat = p["latency"]
    # Little's law, loosely: concurrency / mean latency bounds the answered rate from above.
    assert p["throughput_per_s"] <= CONCURRENCY / (lat["mean_ms"] / 1000) * (1 + THROUGHPUT_TOLERANCE)
    assert p["client_send_lag"]["max_ms"] < 1.0  # closed loop: sent the moment it meant to


def test_report_records_paths_relative_to_the_repository(report: dict) -> None:
    assert report["args"]["models"] == "models"  # the default, REPO / "models", as a reader's checkout has it
    assert report["args"]["out"] == str(Path(report["_png"]).with_suffix(".json"))  # outside the repository: as given


def test_plot_is_written(report: dict) -> None:
    with Image.open(report["_png"]) as im:
        assert im.format == "PNG" and im.width > 500 and im.height > 500
        extrema = im.convert("L").getextrema()
    assert extrema[0] < extrema[1]  # not blank


def test_bad_arguments_are_refused(tmp_path: Path) -> None:
    done = run_load("--rates", "10", cwd=tmp_path)
    assert done.returncode == 2 and "--start-service" in done.stderr
    done = run_load("--http", "http://127.0.0.1:9", "--rates", "0", cwd=tmp_path)
    assert done.returncode == 2 and "positive" in done.stderr


# ---------------------------------------------------------------- 429 + Retry-After

REFUSED = 4  # the first POSTs the busy server refuses, one per closed-loop client
RETRY_AFTER_S = 1


class _BusyServer(ThreadingHTTPServer):
    """A real HTTP server that answers the first REFUSED ``POST /grasps`` with 429 + ``Retry-After`` and
    every later one with 200; it notes when each POST arrived."""

    def __init__(self) -> None:
        super().__init__(("127.0.0.1", 0), _BusyHandler)
        self.arrivals: list[float] = []
        self.lock = threading.Lock()


class _BusyHandler(BaseHTTPRequestHandler):
    protocol_version = "HTTP/1.1"
    server: _BusyServer

    def _reply(self, status: int, body: dict | None, headers: dict[str, str] | None = None) -> None:
        data = json.dumps(body).encode() if body is not None else b""
        self.send_response(status)
        for k, v in {"Content-Type": "application/json", "Content-Length": str(len(data)), **(headers or {})}.items():
            self.send_header(k, v)
        self.end_headers()
        self.wfile.write(data)

    def do_GET(self) -> None:  # noqa: N802 (http.server's name)
        if self.path == "/v2":
            self._reply(200, {"models": []})
        else:
            self._reply(404, None)

    def do_POST(self) -> None:  # noqa: N802
        self.rfile.read(int(self.headers["Content-Length"]))
        with self.server.lock:
            self.server.arrivals.append(time.perf_counter())
            n = len(self.server.arrivals)
        if n <= REFUSED:
            self._reply(429, {"error": {"code": "queue_full", "message": "busy"}},
                        {"Retry-After": str(RETRY_AFTER_S)})
        else:
            self._reply(200, {"timing_ms": {"total": 1.0}, "grasps": []})

    def log_message(self, *args: object) -> None:
        pass


def test_closed_loop_clients_honour_retry_after(tmp_path: Path) -> None:
    server = _BusyServer()
    threading.Thread(target=server.serve_forever, daemon=True).start()
    try:
        out = tmp_path / "busy.json"
        done = run_load("--http", f"http://127.0.0.1:{server.server_address[1]}", "--protocols", "http",
                        "--modes", "closed", "--concurrency", str(REFUSED), "--duration", "2.5", "--warmup", "0",
                        "--out", str(out), cwd=tmp_path)
        assert done.returncode == 0, done.stdout + done.stderr
    finally:
        server.shutdown()
        server.server_close()
    (phase,) = json.loads(out.read_text())["phases"]
    assert phase["outcomes"]["http_429"] == REFUSED and phase["outcomes"]["ok"] > 0, phase["outcomes"]
    arrivals = server.arrivals
    # Every client was refused once; none came back before the Retry-After it was given had passed.
    assert arrivals[REFUSED] - arrivals[0] >= RETRY_AFTER_S - 0.01, arrivals[: REFUSED + 1]
    assert arrivals[REFUSED - 1] - arrivals[0] < RETRY_AFTER_S / 2  # the four first tries went at once
