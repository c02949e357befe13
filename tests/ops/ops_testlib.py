"""Helpers of the operations tests: free ports, the service and Prometheus as real subprocesses, mixed load."""

from __future__ import annotations

import contextlib
import io
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import grpc
import httpx
import numpy as np
from PIL import Image

from grasp_rpc.v1 import grasp_pb2, grasp_pb2_grpc

REPO = Path(__file__).resolve().parents[2]
START_TIMEOUT_S = 120.0
STOP_TIMEOUT_S = 30.0
POLL_S = 0.1
LOG_TAIL_CHARS = 4000
FRAME_W, FRAME_H = 640, 480
MAX_BATCH = 4
# The ops tests' service: one session micro-batching up to MAX_BATCH, so the batch-size panel moves.
HEADER_TIMEOUT_S = 2.0  # short, so the load's one idle connection is closed (and counted) within it
SERVICE_ENV = {"GRASP_SESSIONS": "1", "GRASP_MAX_BATCH": str(MAX_BATCH), "GRASP_MAX_WAIT_MS": "5",
               "GRASP_WARMUP_RUNS": "1", "GRASP_DECODE_THREADS": "2", "GRASP_LOG_LEVEL": "INFO",
               "GRASP_HEADER_TIMEOUT_S": str(HEADER_TIMEOUT_S)}


def free_port() -> int:
    """A TCP port free on loopback right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def camera_jpeg(seed: int = 0, width: int = FRAME_W, height: int = FRAME_H) -> bytes:
    """A camera-sized JPEG (H, W) with a gradient and a few boxes."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:height, 0:width]
    img = np.stack([xx * 255 // (width - 1), yy * 255 // (height - 1), np.full_like(xx, 128)], 2).astype(np.uint8)
    for _ in range(5):
        x0, y0 = rng.integers(0, width - 80), rng.integers(0, height - 60)
        img[y0:y0 + 60, x0:x0 + 80] = rng.integers(0, 256, 3)
    buf = io.BytesIO()
    Image.fromarray(img).save(buf, format="JPEG", quality=90)
    return buf.getvalue()


@dataclass
class Process:
    """A subprocess with its log file."""

    proc: subprocess.Popen
    log: Path

    def log_tail(self) -> str:
        return self.log.read_text(errors="replace")[-LOG_TAIL_CHARS:] if self.log.exists() else ""

    def alive(self) -> bool:
        return self.proc.poll() is None

    def stop(self) -> int | None:
        """SIGTERM, then wait (SIGKILL after STOP_TIMEOUT_S); the exit code, None if it had to be killed."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                return self.proc.wait(STOP_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
                return None
        return self.proc.returncode


def spawn(cmd: list[str], log: Path, env: dict[str, str] | None = None) -> Process:
    handle = log.open("wb")
    try:
        proc = subprocess.Popen(cmd, stdout=handle, stderr=subprocess.STDOUT, env={**os.environ, **(env or {})},
                                cwd=REPO)
    finally:
        handle.close()
    return Process(proc, log)


def wait_http(url: str, process: Process, timeout_s: float = START_TIMEOUT_S) -> None:
    """Poll ``url`` until it answers 200; fail with the process log if it dies or time runs out.

    An ``https`` URL is asked as kubelet's probes ask: without verifying the certificate."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        with contextlib.suppress(httpx.HTTPError):
            if httpx.get(url, timeout=2, verify=False).status_code == 200:
                return
        if not process.alive():
            raise RuntimeError(f"{process.proc.args[0]} exited ({process.proc.returncode}):\n{process.log_tail()}")
        time.sleep(POLL_S)
    raise TimeoutError(f"{url} not 200 after {timeout_s} s:\n{process.log_tail()}")


@dataclass
class ServiceProcess:
    """``python -m service`` on free loopback ports."""

    process: Process
    http_port: int
    grpc_port: int
    env: dict[str, str]

    @property
    def url(self) -> str:
        scheme = "https" if self.env.get("GRASP_TLS_CERT_FILE") else "http"
        return f"{scheme}://127.0.0.1:{self.http_port}"

    @property
    def grpc_target(self) -> str:
        return f"127.0.0.1:{self.grpc_port}"


@contextlib.contextmanager
def service_process(models_dir: Path, log: Path, env: dict[str, str]) -> Iterator[ServiceProcess]:
    """Start the service (the module entry point, as the image runs it); SIGTERM it after."""
    http_port, grpc_port = free_port(), free_port()
    cmd = [sys.executable, "-m", "service", "--host", "127.0.0.1", "--http-port", str(http_port),
           "--grpc-port", str(grpc_port), "--models", str(models_dir)]
    svc = ServiceProcess(spawn(cmd, log, env), http_port, grpc_port, env)
    try:
        wait_http(f"{svc.url}/v2/health/ready", svc.process)
        yield svc
    finally:
        svc.process.stop()


# ------------------------------------------------------------------ mixed load


@dataclass
class LoadCounts:
    """What the client sent and got, keyed as the server's request metric is: (route, status)."""

    answered: Counter  # (route, status) -> responses
    stream_sent: int = 0
    stream_answered: int = 0
    stream_dropped: int = 0  # per the server's dropped_before on the last result
    idle_closed: int = 0  # idle connections the service closed at its header deadline


HTTP_ROUTE = "/grasps"
STREAM_ROUTE = "/grasp.v1.GraspDetector/DetectStream"


def _paced(seconds: float, rate: float) -> Iterator[int]:
    """Yield 0, 1, ... at ``rate`` per second for ``seconds`` (sleeping between)."""
    start = time.perf_counter()
    for i in range(int(seconds * rate)):
        delay = start + i / rate - time.perf_counter()
        if delay > 0:
            time.sleep(delay)
        yield i


PRIME_FRAMES = 8
PRIME_TRIES = 3


def prime_stream_counters(grpc_target: str, image: bytes) -> None:
    """Make the service create its stream-frame counter series (received, processed, dropped).

    The service creates a labelled series on its first increment, and Prometheus's
    ``rate``/``increase`` cannot see the step from "absent" to the first value, so the
    first drops after a start would be invisible.  Sending a burst of frames at once
    (the server drops all but the newest pending one) creates them before the measurement.
    """
    for _ in range(PRIME_TRIES):
        with grpc.insecure_channel(grpc_target) as channel:
            stub = grasp_pb2_grpc.GraspDetectorStub(channel)
            burst = (grasp_pb2.Frame(frame_id=i, image=image) for i in range(PRIME_FRAMES))
            results = list(stub.DetectStream(burst, timeout=START_TIMEOUT_S))
        if results and results[-1].dropped_before > 0:
            return
    raise AssertionError(f"{PRIME_TRIES} bursts of {PRIME_FRAMES} frames and the server dropped none")


OBJECT_EVERY = 4
OBJECT_CLASS = "hammer"


def mixed_load(url: str, grpc_target: str, seconds: float, http_rate: float, stream_fps: float,
               burst: int) -> LoadCounts:
    """A few seconds of every kind of traffic the dashboard shows, from threads.

    Good JPEGs to both models (every ``OBJECT_EVERY``-th to ``multi`` asking for
    ``OBJECT_CLASS``), unsupported media types (415), truncated JPEGs (400),
    a bad ``top_k`` (422), and one DetectStream at ``stream_fps`` with a burst of
    ``burst`` frames sent at once half-way (so the server drops some), and one connection that sends
    nothing (closed at the header deadline).
    """
    counts = LoadCounts(Counter())
    lock = threading.Lock()
    jpeg = [camera_jpeg(i) for i in range(4)]
    bad = [({"Content-Type": "text/plain"}, b"not an image", {}),
           ({"Content-Type": "image/jpeg"}, jpeg[0][: len(jpeg[0]) // 3], {}),
           ({"Content-Type": "image/jpeg"}, jpeg[1], {"top_k": "0"})]

    def http_worker(model: str, rate: float, bad_requests: bool) -> None:
        with httpx.Client(base_url=url, timeout=30) as c:
            for i in _paced(seconds, rate):
                if bad_requests:
                    headers, body, params = bad[i % len(bad)]
                else:
                    headers, body, params = {"Content-Type": "image/jpeg"}, jpeg[i % len(jpeg)], {"model": model}
                    if model == "multi" and i % OBJECT_EVERY == 0:  # object-conditioned requests too
                        params["object"] = OBJECT_CLASS
                r = c.post(HTTP_ROUTE, content=body, headers=headers, params=params)
                with lock:
                    counts.answered[(HTTP_ROUTE, str(r.status_code))] += 1

    def frames() -> Iterator[grasp_pb2.Frame]:
        half = int(seconds * stream_fps) // 2
        for i in _paced(seconds, stream_fps):
            n = burst if i == half else 1
            for k in range(n):
                counts.stream_sent += 1
                yield grasp_pb2.Frame(frame_id=counts.stream_sent, capture_time_ns=time.time_ns(),
                                      image=jpeg[(i + k) % len(jpeg)])

    def stream_worker() -> None:
        with grpc.insecure_channel(grpc_target) as channel:
            stub = grasp_pb2_grpc.GraspDetectorStub(channel)
            for res in stub.DetectStream(frames(), timeout=seconds + START_TIMEOUT_S):
                status = "OK" if not res.error.code else res.error.code
                counts.stream_answered += 1
                counts.stream_dropped = res.dropped_before
                with lock:
                    counts.answered[(STREAM_ROUTE, status)] += 1

    def idle_worker() -> None:
        """One client that connects and sends nothing: the service closes it at its header deadline."""
        host, port = url.rsplit("//", 1)[1].rsplit(":", 1)
        with socket.create_connection((host, int(port)), timeout=seconds + START_TIMEOUT_S) as sock:
            while sock.recv(4096):
                pass
        counts.idle_closed += 1

    workers = [threading.Thread(target=http_worker, args=("multi", http_rate, False)),
               threading.Thread(target=http_worker, args=("single", http_rate / 2, False)),
               threading.Thread(target=http_worker, args=("multi", http_rate / 4, True)),
               threading.Thread(target=stream_worker), threading.Thread(target=idle_worker)]
    errors: list[BaseException] = []

    def guarded(t: threading.Thread) -> None:
        try:
            t.run()
        except BaseException as e:  # re-raised in the caller below
            errors.append(e)

    threads = [threading.Thread(target=guarded, args=(w,)) for w in workers]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    if errors:
        raise errors[0]
    return counts
