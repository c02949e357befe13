"""``python -m service`` as a process: start-up logs, no torch, SIGTERM draining, grace period, bad config."""

from __future__ import annotations

import os
import re
import signal
import socket
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import httpx
import onnxruntime as ort
import pytest
from service_testlib import ServiceProcess, camera_frame, encode, wait_ready, wait_until

SERVICE_MODULES = ["service", "service.__main__", "service.app", "service.engine", "service.errors",
                   "service.grpc_server", "service.http_app", "service.images", "service.metrics",
                   "service.pipeline", "service.render", "service.results", "service.settings"]
IN_FLIGHT = re.compile(r"^grasp_in_flight_requests ([\d.]+)$", re.MULTILINE)


def _post(url: str, data: bytes) -> int | str:
    """POST /grasps; the status code, or the name of the transport error."""
    try:
        return httpx.post(f"{url}/grasps", content=data, timeout=60, headers={"Content-Type": "image/jpeg"}
                          ).status_code
    except httpx.HTTPError as e:
        return type(e).__name__


def _in_flight(client: httpx.Client) -> float:
    m = IN_FLIGHT.search(client.get("/metrics").text)
    return float(m.group(1)) if m else 0.0


def test_importing_the_service_does_not_import_torch():
    code = (f"import sys\nfor m in {SERVICE_MODULES!r}: __import__(m)\n"
            "assert 'torch' not in sys.modules, 'torch was imported'\nprint('ok')")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr


def test_sigterm_drains_in_flight_work_then_exits(slow_models_dir):
    svc = ServiceProcess(slow_models_dir, GRASP_SESSIONS="1", GRASP_SHUTDOWN_GRACE_S="20")
    try:
        svc.wait_for("ready: models")
        assert any("loaded model multigrasp" in line for line in svc.log)
        assert any("loaded model singlegrasp" in line for line in svc.log)
        wait_ready(svc.url, lambda: svc.proc.poll() is None)
        maps = Path(f"/proc/{svc.proc.pid}/maps").read_text()
        assert "libtorch" not in maps, "the serving process loaded torch"

        data = encode(camera_frame())
        n = 5
        with ThreadPoolExecutor(n) as pool, httpx.Client(base_url=svc.url, timeout=30) as client:
            futures = [pool.submit(_post, svc.url, data) for _ in range(n)]
            wait_until(lambda: _in_flight(client) >= 2, "requests in flight")
            admitted = _in_flight(client)
            svc.proc.send_signal(signal.SIGTERM)
            svc.wait_for("draining")
            assert client.get("/v2/health/ready").status_code == 503
            refused = client.post("/grasps", content=data, headers={"Content-Type": "image/jpeg"})
            assert refused.status_code == 503
            codes = [f.result() for f in futures]
            # Everything admitted before the signal finishes; what came after is refused.
            assert codes.count(200) >= admitted and set(codes) <= {200, 503, "ConnectError"}
        assert svc.finish(30) == 0
        assert any("stopped in" in line for line in svc.log)
    finally:
        svc.kill()


def test_grace_period_bounds_the_stop(slow_models_dir):
    grace_s = 0.2
    svc = ServiceProcess(slow_models_dir, GRASP_SESSIONS="1", GRASP_QUEUE_SIZE="64",
                         GRASP_SHUTDOWN_GRACE_S=str(grace_s))
    try:
        svc.wait_for("ready: models")
        data = encode(camera_frame())
        n = 48  # 0.5-2 s of work for one session, whatever the machine: well over the grace period
        with ThreadPoolExecutor(n) as pool:
            futures = [pool.submit(_post, svc.url, data) for _ in range(n)]
            with httpx.Client(base_url=svc.url, timeout=30) as client:
                wait_until(lambda: _in_flight(client) >= 2, "requests in flight")
            t0 = time.monotonic()
            svc.proc.send_signal(signal.SIGTERM)
            assert svc.finish(30) == 0
            took = time.monotonic() - t0
            outcomes = [f.result() for f in futures]
        assert took < grace_s + 5.0, f"stop took {took:.1f} s"
        assert 200 in outcomes and any(o != 200 for o in outcomes)
        assert any("grace period over" in line for line in svc.log)
    finally:
        svc.kill()


@pytest.mark.parametrize("args, words", [
    (["--models", "/nonexistent/models"], "no ONNX models"),
    (["--http-port", "99999"], "http_port"),
])
def test_bad_configuration_exits_with_a_clear_message(args, words):
    out = subprocess.run([sys.executable, "-m", "service", *args], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 2
    assert words in out.stdout + out.stderr


def test_bad_settings_never_print_a_token():
    token = "a-secret-token-" + "z" * 20
    for bad, words in (({"GRASP_TLS_CERT_FILE": "/no/key/given.pem"}, "go together"),
                       ({"GRASP_HTTP_PORT": "99999"}, "http_port")):
        env = {**os.environ, "GRASP_ACCESS_TOKENS": token, **bad}
        out = subprocess.run([sys.executable, "-m", "service"], capture_output=True, text=True, timeout=120,
                             env=env)
        assert out.returncode == 2 and words in out.stdout
        assert token[:12] not in out.stdout + out.stderr and token[-12:] not in out.stdout + out.stderr



@pytest.mark.skipif("CUDAExecutionProvider" in ort.get_available_providers(), reason="this onnxruntime has CUDA")
def test_a_provider_that_is_not_there_fails_at_start_not_at_the_first_request(models_dir):
    # this machine's onnxruntime has no CUDA provider: asking for it must stop the start, before listening
    out = subprocess.run([sys.executable, "-m", "service", "--models", str(models_dir), "--host", "127.0.0.1",
                          "--http-port", "0", "--grpc-port", "0"], capture_output=True, text=True, timeout=120,
                         env={**os.environ, "GRASP_PROVIDER": "cuda"})
    assert out.returncode == 2
    log = out.stdout + out.stderr
    assert "cannot start" in log and "execution provider 'cuda' (CUDAExecutionProvider) is not available" in log
    assert "CPUExecutionProvider" in log and "gpu extra" in log and "listening" not in log


def test_port_in_use_exits_with_a_clear_message(models_dir):
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        out = subprocess.run([sys.executable, "-m", "service", "--models", str(models_dir), "--host",
                              "127.0.0.1", "--http-port", str(port), "--grpc-port", "0"],
                             capture_output=True, text=True, timeout=120)
    assert out.returncode == 2
    assert "cannot serve" in out.stderr and "in use" in out.stderr


@pytest.mark.parametrize(("loop", "module"), [("uvloop", "uvloop"), ("asyncio", "asyncio")])
def test_event_loop_and_gil_switch_interval_come_from_the_settings(models_dir, loop, module):
    proc = ServiceProcess(models_dir, GRASP_EVENT_LOOP=loop, GRASP_GIL_SWITCH_INTERVAL_MS="2.5")
    try:
        m = proc.wait_for(r"event loop ([\w.]+); GIL switch interval ([\d.]+) ms")
        assert m.group(1).startswith(module) and float(m.group(2)) == pytest.approx(2.5)
        wait_ready(proc.url, lambda: proc.proc.poll() is None)
        assert _post(proc.url, encode(camera_frame())) == 200
    finally:
        proc.proc.send_signal(signal.SIGTERM)
        assert proc.finish(60) == 0
