"""gRPC client against a real loopback server: Detect, DetectStream, deadlines, reconnect, staleness."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from grpc_health.v1 import health, health_pb2
from robot_testlib import FakeDetector, grid_grasps, serve

from robot.sources import CallableSource
from robot.streaming import CameraStream, GraspClient, ServiceUnavailable, StreamSettings

W, H = 96, 64


def _source(limit: int | None = None, sleep_s: float = 0.0) -> CallableSource:
    count = {"n": 0}

    def grab():
        count["n"] += 1
        if limit is not None and count["n"] > limit:
            return None
        time.sleep(sleep_s)
        img = np.full((H, W, 3), count["n"] % 255, np.uint8)
        return img, None, None

    return CallableSource(grab, name="test-cam")


def _fast(target: str, **kw) -> StreamSettings:
    base = dict(
        target=target,
        connect_timeout_s=1.0,
        response_timeout_s=0.5,
        backoff_initial_s=0.05,
        backoff_max_s=0.2,
        detect_timeout_s=1.0,
    )
    base.update(kw)
    return StreamSettings(**base)


def test_detect_returns_ranked_grasps_in_frame_pixels(fake_service):
    servicer, target = fake_service
    with GraspClient(_fast(target)) as client:
        client.wait_ready()
        frame = _source().read()
        det = client.detect(frame)
    assert det.frame_id == frame.frame_id and det.capture_time_ns == frame.stamp_ns
    np.testing.assert_allclose(det.rects, np.array(grid_grasps(W, H))[:, :5], rtol=1e-6)
    assert (det.width, det.height, det.model_version) == (W, H, "fake-1")
    assert det.age_s() >= 0


def test_detect_deadline_and_unreachable_service(fake_service):
    servicer, target = fake_service
    servicer.delay_s = 0.5
    with (
        GraspClient(_fast(target, detect_timeout_s=0.1)) as client,
        pytest.raises(ServiceUnavailable, match="DEADLINE_EXCEEDED"),
    ):
        client.detect(_source().read())
    with (
        GraspClient(_fast("127.0.0.1:1", connect_timeout_s=0.3)) as client,
        pytest.raises(ServiceUnavailable, match="not reachable"),
    ):
        client.wait_ready()


def test_wait_ready_waits_until_the_service_serves():
    # the real service listens before its models load and says NOT_SERVING until then
    checker = health.HealthServicer()
    checker.set("", health_pb2.HealthCheckResponse.NOT_SERVING)
    server, port = serve(FakeDetector(), health=checker)
    try:
        with (GraspClient(_fast(f"127.0.0.1:{port}", connect_timeout_s=0.5)) as client,
              pytest.raises(ServiceUnavailable, match="not serving within 0.5 s")):
            client.wait_ready()
        threading.Timer(0.4, checker.set, ("", health_pb2.HealthCheckResponse.SERVING)).start()
        with GraspClient(_fast(f"127.0.0.1:{port}", connect_timeout_s=5.0)) as client:
            t0 = time.monotonic()
            client.wait_ready()
            assert time.monotonic() - t0 >= 0.3
    finally:
        server.stop(grace=None)


def test_stream_answers_every_frame_of_a_finite_source(fake_service):
    servicer, target = fake_service
    with CameraStream(_source(limit=6), _fast(target)) as stream:
        deadline = time.monotonic() + 5
        while not stream.exhausted and time.monotonic() < deadline:
            time.sleep(0.02)
        assert stream.exhausted
        assert stream.stats.frames_sent == 6 and stream.stats.results == 6
        det, frame = stream.latest(max_age_s=5.0)
    assert det.frame_id == frame.frame_id and len(det) == 3
    assert servicer.streams == 1


def test_stale_results_are_not_handed_out(fake_service):
    _, target = fake_service
    with CameraStream(_source(limit=1), _fast(target)) as stream:
        assert stream.wait_result(0, timeout_s=3) is not None
        time.sleep(0.2)
        assert stream.latest(max_age_s=0.1) is None
        assert stream.latest(max_age_s=5.0) is not None
        assert stream.stats.stale_refused == 1


def test_reconnects_after_server_restart_with_backoff():
    servicer = FakeDetector()
    server, port = serve(servicer)
    target = f"127.0.0.1:{port}"
    with CameraStream(_source(sleep_s=0.01), _fast(target)) as stream:
        first = stream.wait_result(0, timeout_s=3)
        assert first is not None
        server.stop(grace=None).wait()
        time.sleep(0.3)
        assert stream.stats.reconnects >= 1  # retrying while the server is down
        servicer2 = FakeDetector()
        server2, _ = serve(servicer2, port)
        try:
            again = stream.wait_result(first[0].frame_id, timeout_s=5)
            assert again is not None and again[0].frame_id > first[0].frame_id
            assert servicer2.streams >= 1
        finally:
            server2.stop(grace=None)
    assert stream.stats.last_error


def test_answer_deadline_triggers_reconnect(fake_service):
    servicer, target = fake_service
    with CameraStream(_source(sleep_s=0.01), _fast(target, response_timeout_s=0.3, max_in_flight=1)) as stream:
        first = stream.wait_result(0, timeout_s=3)
        assert first is not None
        servicer.stall.set()
        time.sleep(0.8)
        assert "no result within" in stream.stats.last_error
        servicer.stall.clear()
        again = stream.wait_result(first[0].frame_id, timeout_s=5)
        assert again is not None
        assert servicer.streams >= 2 and stream.stats.reconnects >= 1


def test_frame_errors_are_never_handed_out_and_scale_is_sent(fake_service):
    servicer, target = fake_service
    servicer.fail_nth = {2, 4}  # the 2nd and the last frame fail
    with CameraStream(_source(limit=4), _fast(target, scale=0.5)) as stream:
        deadline = time.monotonic() + 5
        while not stream.exhausted and time.monotonic() < deadline:
            time.sleep(0.02)
        det, _ = stream.latest(max_age_s=5.0)
    assert stream.stats.frame_errors == 2 and "deadline_exceeded" in stream.stats.last_error
    assert stream.stats.results == 4 and not det.error and len(det) == 3
    assert det.frame_id == servicer.frame_ids[2]  # the newest frame that was served
    assert servicer.scales and set(servicer.scales) == {0.5}
