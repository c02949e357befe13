"""The robot client against the real grasp service (``python -m service``) and the shipped models."""

from __future__ import annotations

import importlib.util
import json
import os
import socket
import subprocess
import sys
import time

import numpy as np
import pytest
from robot_testlib import CONFIGS

from grasp import manifest
from robot.sources import CallableSource
from robot.streaming import CameraStream, GraspClient, StreamSettings

MODELS = manifest.SHIPPED_MODELS_DIR
pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(
        not manifest.has_manifest(MODELS)
        or importlib.util.find_spec("onnxruntime") is None
        or importlib.util.find_spec("service") is None,
        reason="needs the service package, the serve extra and the shipped models (models/manifest.json)",
    ),
]
START_TIMEOUT_S = 60.0
FRAMES = 4


def _wait_serving(target: str, timeout_s: float) -> None:
    """Until grpc.health.v1 says SERVING: the listeners bind before the models load (slow on a busy machine)."""
    import grpc
    from grpc_health.v1 import health_pb2, health_pb2_grpc

    deadline = time.monotonic() + timeout_s
    with grpc.insecure_channel(target) as channel:
        stub = health_pb2_grpc.HealthStub(channel)
        while True:
            status = stub.Check(health_pb2.HealthCheckRequest(), timeout=5).status
            if status == health_pb2.HealthCheckResponse.SERVING:
                return
            assert time.monotonic() < deadline, f"the service at {target} was not ready in {timeout_s} s"
            time.sleep(0.2)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def service_target():
    port = _free_port()
    env = dict(os.environ, GRASP_SESSIONS="1", GRASP_DECODE_THREADS="1", GRASP_WARMUP_RUNS="0")
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "service",
            "--models",
            str(MODELS),
            "--host",
            "127.0.0.1",
            "--grpc-port",
            str(port),
            "--http-port",
            "0",
        ],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    target = f"127.0.0.1:{port}"
    try:
        with GraspClient(StreamSettings(target=target, connect_timeout_s=START_TIMEOUT_S)) as client:
            client.wait_ready()
        _wait_serving(target, START_TIMEOUT_S)
        yield target
    finally:
        proc.terminate()
        proc.wait(30)


def test_detect_stream_against_the_service(service_target):
    rng = np.random.default_rng(0)
    frames = iter([rng.integers(0, 255, (480, 640, 3), dtype=np.uint8) for _ in range(FRAMES)])
    source = CallableSource(lambda: next(((f, None, None) for f in frames), None))
    settings = StreamSettings(target=service_target, response_timeout_s=20.0, top_k=5)
    with CameraStream(source, settings) as stream:
        deadline = time.monotonic() + 60
        while not stream.exhausted and time.monotonic() < deadline:
            time.sleep(0.05)
        assert stream.exhausted
        item = stream.latest(max_age_s=60)
    assert item is not None, stream.stats  # frame errors (e.g. deadline_exceeded) are never handed out
    det, frame = item
    assert stream.stats.results + det.dropped_before >= FRAMES - 1
    assert det.frame_id == frame.frame_id and (det.width, det.height) == (640, 480)
    assert 0 < len(det) <= 5, det
    assert np.all(np.diff(det.scores) <= 1e-6), det.scores  # ranked
    assert det.model_version


def test_sim_pick_against_the_service(service_target):
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "robot.cli",
            "pick",
            "--sim",
            "--config",
            str(CONFIGS / "sim_fixed_camera.yaml"),
            "--service",
            service_target,
            "--trials",
            "2",
            "--seed",
            "1",
        ],
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    summary = json.loads(out.stdout)
    assert summary["trials"] == 2 and summary["model_version"]
    assert summary["model"] == manifest.load().default  # the manifest's one default (multi)
    assert 0.0 <= summary["success_rate"] <= 1.0
    assert {r["object"] for r in summary["records"]} <= {f"random_urdfs/{i:03d}" for i in range(900, 1000)}
