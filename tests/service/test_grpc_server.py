"""gRPC over a real channel: Detect, DetectStream (ids, drops), errors, health, reflection, keepalive."""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import grpc
import pytest
from grpc_health.v1 import health_pb2, health_pb2_grpc
from grpc_reflection.v1alpha import reflection_pb2, reflection_pb2_grpc
from service_testlib import (
    Running,
    assert_same_grasps,
    camera_frame,
    encode,
    make_settings,
    running,
    wait_until,
)

from grasp_rpc.v1 import grasp_pb2, grasp_pb2_grpc
from service.grpc_server import SERVICE_NAME, server_options

N_STREAM = 200
RPC_TIMEOUT_S = 30.0


@pytest.fixture()
def stub(svc: Running) -> Iterator[grasp_pb2_grpc.GraspDetectorStub]:
    with grpc.insecure_channel(svc.grpc_target) as channel:
        yield grasp_pb2_grpc.GraspDetectorStub(channel)


def _as_json(result: grasp_pb2.GraspResult) -> list[dict]:
    return [{"center": [g.center.x, g.center.y], "width": g.width, "height": g.height, "angle": g.angle,
             "score": g.score, "corners": [[p.x, p.y] for p in g.corners]} for g in result.grasps]


def test_detect_equals_the_http_answer(stub, http, cornell_images):
    for path in cornell_images[:2]:
        data = path.read_bytes()
        frame = grasp_pb2.Frame(frame_id=7, capture_time_ns=123, image=data, top_k=4, scale=1.0)
        result = stub.Detect(frame, timeout=RPC_TIMEOUT_S)
        want = http.post("/grasps", content=data, headers={"Content-Type": "image/jpeg"},
                         params={"scale": 1, "top_k": 4}).json()
        assert (result.frame_id, result.capture_time_ns) == (7, 123)
        assert (result.model, result.model_version) == (want["model"], want["model_version"])
        assert (result.width, result.height) == (224, 224)
        assert result.found and not result.HasField("error")
        assert result.timing.total_ms >= result.timing.inference_ms > 0
        assert_same_grasps(_as_json(result), want["grasps"], rel=1e-5, abs_px=1e-3)


def test_detect_single_model_and_default_top_k(stub):
    result = stub.Detect(grasp_pb2.Frame(image=encode(camera_frame()), model="single"), timeout=RPC_TIMEOUT_S)
    assert result.model == "single" and len(result.grasps) == 1  # K = 1
    result = stub.Detect(grasp_pb2.Frame(image=encode(camera_frame())), timeout=RPC_TIMEOUT_S)
    assert result.model == "multi" and 1 <= len(result.grasps) <= 5


@pytest.mark.parametrize("frame, code, words", [
    (grasp_pb2.Frame(image=b"not an image"), grpc.StatusCode.INVALID_ARGUMENT, "not a JPEG or PNG"),
    (grasp_pb2.Frame(image=b""), grpc.StatusCode.INVALID_ARGUMENT, "empty"),
    (grasp_pb2.Frame(image=encode(camera_frame()), model="huge"), grpc.StatusCode.INVALID_ARGUMENT, "huge"),
    (grasp_pb2.Frame(image=encode(camera_frame()), top_k=10_000), grpc.StatusCode.INVALID_ARGUMENT, "top_k"),
    (grasp_pb2.Frame(image=encode(camera_frame()), object="banana"), grpc.StatusCode.INVALID_ARGUMENT,
     "object"),
    (grasp_pb2.Frame(image=encode(camera_frame()), rule="highest_score"), grpc.StatusCode.INVALID_ARGUMENT,
     "applies to object requests"),
], ids=["garbage", "empty", "model", "top_k", "object", "rule-without-object"])
def test_detect_errors_map_to_status_codes(stub, frame, code, words):
    with pytest.raises(grpc.RpcError) as info:
        stub.Detect(frame, timeout=RPC_TIMEOUT_S)
    assert info.value.code() == code
    assert words in info.value.details()


def test_stream_of_200_frames_in_lockstep_returns_every_id_in_order(stub):
    data = encode(camera_frame())
    outbox: queue.Queue = queue.Queue()

    def frames() -> Iterator[grasp_pb2.Frame]:
        for i in range(N_STREAM):
            yield grasp_pb2.Frame(frame_id=1000 + i, capture_time_ns=i * 25_000_000, image=data)
            outbox.get(timeout=RPC_TIMEOUT_S)  # the next frame only once this one is answered

    ids = []
    for result in stub.DetectStream(frames(), timeout=120):
        assert not result.HasField("error"), result.error
        assert result.capture_time_ns == (result.frame_id - 1000) * 25_000_000
        assert result.dropped_before == 0
        assert result.grasps
        ids.append(result.frame_id)
        outbox.put(None)
    assert ids == [1000 + i for i in range(N_STREAM)]


def test_stream_faster_than_served_drops_older_frames_and_counts_them(slow_models_dir):
    with running(make_settings(slow_models_dir, sessions=1)) as run, \
            grpc.insecure_channel(run.grpc_target) as channel:
        stub = grasp_pb2_grpc.GraspDetectorStub(channel)
        data = encode(camera_frame())
        frames = (grasp_pb2.Frame(frame_id=i, image=data) for i in range(N_STREAM))
        results = list(stub.DetectStream(frames, timeout=120))
        ids = [r.frame_id for r in results]
        assert ids == sorted(set(ids)), "results come once each, in order"
        assert ids[-1] == N_STREAM - 1, "the newest frame is always served"
        assert len(ids) < N_STREAM, "a 40 ms model cannot keep up with a burst"
        final = results[-1].dropped_before
        assert len(ids) + final == N_STREAM
        drops = [r.dropped_before for r in results]
        assert drops == sorted(drops)
        assert run.metric("grasp_stream_frames_total", outcome="dropped") == final
        assert run.metric("grasp_stream_frames_total", outcome="received") == N_STREAM
        assert run.metric("grasp_stream_frames_total", outcome="processed") == len(ids)


def test_stream_bad_frame_gets_an_error_result_and_the_stream_goes_on(stub):
    outbox: queue.Queue = queue.Queue()
    good = encode(camera_frame())

    def frames() -> Iterator[grasp_pb2.Frame]:
        for i, image in enumerate([good, b"garbage", good]):
            yield grasp_pb2.Frame(frame_id=i, image=image)
            outbox.get(timeout=RPC_TIMEOUT_S)

    results = []
    for r in stub.DetectStream(frames(), timeout=60):
        results.append(r)
        outbox.put(None)
    assert [r.frame_id for r in results] == [0, 1, 2]
    assert results[1].error.code == "bad_image" and not results[1].grasps
    assert results[0].grasps and results[2].grasps and not results[2].HasField("error")


def test_overload_gives_resource_exhausted_with_retry_after(slow_models_dir):
    with running(make_settings(slow_models_dir, sessions=1, queue_size=2)) as run, \
            grpc.insecure_channel(run.grpc_target) as channel:
        stub = grasp_pb2_grpc.GraspDetectorStub(channel)
        health = health_pb2_grpc.HealthStub(channel)
        frame = grasp_pb2.Frame(image=encode(camera_frame()))
        calls = [stub.Detect.future(frame, timeout=RPC_TIMEOUT_S) for _ in range(24)]
        assert health.Check(health_pb2.HealthCheckRequest()).status == health_pb2.HealthCheckResponse.SERVING
        codes = [c.code() for c in calls]
        assert set(codes) == {grpc.StatusCode.OK, grpc.StatusCode.RESOURCE_EXHAUSTED}, codes
        for c in calls:
            if c.code() == grpc.StatusCode.RESOURCE_EXHAUSTED:
                assert "capacity" in c.details()
                assert int(dict(c.trailing_metadata())["retry-after"]) >= 1


def test_a_stream_keeps_its_frames_while_a_flood_of_calls_is_refused(slow_models_dir):
    """Stream frames are admitted past the capacity (service.engine): the flood gets RESOURCE_EXHAUSTED, the
    stream no error result."""
    with running(make_settings(slow_models_dir, sessions=1, queue_size=2)) as run, \
            grpc.insecure_channel(run.grpc_target) as channel:
        stub = grasp_pb2_grpc.GraspDetectorStub(channel)
        image = encode(camera_frame())
        done, codes = threading.Event(), []

        def flood() -> None:  # always more calls in flight than the model's capacity
            while not done.is_set():
                calls = [stub.Detect.future(grasp_pb2.Frame(image=image), timeout=RPC_TIMEOUT_S) for _ in range(16)]
                codes.extend(c.code() for c in calls)

        flooder = threading.Thread(target=flood)
        flooder.start()
        try:
            wait_until(lambda: grpc.StatusCode.RESOURCE_EXHAUSTED in codes, "the flood to be refused", RPC_TIMEOUT_S)
            frames = (grasp_pb2.Frame(frame_id=i, image=image) for i in range(20))
            results = list(stub.DetectStream(frames, timeout=120))
        finally:
            done.set()
            flooder.join()
        assert [r.error.code for r in results if r.HasField("error")] == []
        assert results[-1].frame_id == 19 and len(results) + results[-1].dropped_before == 20


def test_deadline_exceeded_and_dropped_before_compute(slow_models_dir):
    with running(make_settings(slow_models_dir, sessions=1, queue_size=8)) as run, \
            grpc.insecure_channel(run.grpc_target) as channel:
        stub = grasp_pb2_grpc.GraspDetectorStub(channel)
        frame = grasp_pb2.Frame(image=encode(camera_frame()))
        before = run.metric("grasp_batch_size_count", model="multigrasp")
        busy = [stub.Detect.future(frame, timeout=RPC_TIMEOUT_S) for _ in range(4)]
        time.sleep(0.05)
        late = [stub.Detect.future(frame, timeout=0.02) for _ in range(3)]
        assert [c.code() for c in busy] == [grpc.StatusCode.OK] * 4
        assert [c.code() for c in late] == [grpc.StatusCode.DEADLINE_EXCEEDED] * 3
        time.sleep(0.2)  # let the worker pass over the expired jobs
        assert run.metric("grasp_batch_size_count", model="multigrasp") - before == 4


def test_unavailable_while_draining(slow_models_dir):
    with running(make_settings(slow_models_dir, sessions=1, queue_size=8)) as run, \
            grpc.insecure_channel(run.grpc_target) as channel:
        stub = grasp_pb2_grpc.GraspDetectorStub(channel)
        health = health_pb2_grpc.HealthStub(channel)
        frame = grasp_pb2.Frame(image=encode(camera_frame()))
        busy = [stub.Detect.future(frame, timeout=RPC_TIMEOUT_S) for _ in range(5)]
        wait_until(lambda: run.service.pipeline.in_flight >= 2, "requests in flight")
        admitted = run.service.pipeline.in_flight
        run.service.request_stop()
        wait_until(lambda: run.service.pipeline.draining, "draining")
        with pytest.raises(grpc.RpcError) as info:
            stub.Detect(frame, timeout=RPC_TIMEOUT_S)
        assert info.value.code() == grpc.StatusCode.UNAVAILABLE
        status = health.Check(health_pb2.HealthCheckRequest(service=SERVICE_NAME)).status
        assert status == health_pb2.HealthCheckResponse.NOT_SERVING
        codes = [c.code() for c in busy]
        # Everything admitted before the stop finishes; what came after is refused.
        assert codes.count(grpc.StatusCode.OK) >= admitted
        assert set(codes) <= {grpc.StatusCode.OK, grpc.StatusCode.UNAVAILABLE}


def test_health_check_and_watch(svc):
    with grpc.insecure_channel(svc.grpc_target) as channel:
        health = health_pb2_grpc.HealthStub(channel)
        for service in ("", SERVICE_NAME):
            status = health.Check(health_pb2.HealthCheckRequest(service=service), timeout=5).status
            assert status == health_pb2.HealthCheckResponse.SERVING
        with pytest.raises(grpc.RpcError) as info:
            health.Check(health_pb2.HealthCheckRequest(service="nope"), timeout=5)
        assert info.value.code() == grpc.StatusCode.NOT_FOUND
        watch = health.Watch(health_pb2.HealthCheckRequest(service=SERVICE_NAME), timeout=5)
        assert next(watch).status == health_pb2.HealthCheckResponse.SERVING
        watch.cancel()


def test_reflection_lists_the_services(svc):
    with grpc.insecure_channel(svc.grpc_target) as channel:
        stub = reflection_pb2_grpc.ServerReflectionStub(channel)
        request = reflection_pb2.ServerReflectionRequest(list_services="")
        response = next(stub.ServerReflectionInfo(iter([request]), timeout=5))
        names = {s.name for s in response.list_services_response.service}
        assert {SERVICE_NAME, "grpc.health.v1.Health", "grpc.reflection.v1alpha.ServerReflection"} <= names


def test_keepalive_options_tolerate_pings_every_10_s():
    from service.settings import Settings

    opts = dict(server_options(Settings()))
    # Half the fastest client interval: a client timer firing a little early is no strike.
    assert opts["grpc.http2.min_ping_interval_without_data_ms"] <= 5_000
    assert opts["grpc.keepalive_permit_without_calls"] == 1
    assert opts["grpc.http2.max_pings_without_data"] == 0
    assert 10_000 <= opts["grpc.keepalive_time_ms"] <= 30_000


def _idle_stream_survives(target: str, ping_ms: int, idle_s: float) -> bool:
    """Whether an idle stream (Health.Watch) on a channel pinging every ``ping_ms`` lives ``idle_s``.

    A server that finds the pings too frequent sends GOAWAY too_many_pings, which ends the stream.
    """
    options = [("grpc.keepalive_time_ms", ping_ms), ("grpc.keepalive_timeout_ms", 5000),
               ("grpc.keepalive_permit_without_calls", 1), ("grpc.http2.max_pings_without_data", 0)]
    with grpc.insecure_channel(target, options=options) as channel:
        health = health_pb2_grpc.HealthStub(channel)
        watch = health.Watch(health_pb2.HealthCheckRequest(), timeout=idle_s + 10)
        assert next(watch).status == health_pb2.HealthCheckResponse.SERVING
        time.sleep(idle_s)
        alive = watch.is_active()
        watch.cancel()
        return alive


@pytest.mark.slow
def test_keepalive_pings_at_the_allowed_rate_keep_the_connection(models_dir: Path):
    # The defaults (clients ping every >= 10 s, the server allows every 5 s) scaled down 10x.
    with running(make_settings(models_dir, grpc_min_ping_interval_ms=500)) as run:
        assert _idle_stream_survives(run.grpc_target, ping_ms=1000, idle_s=3.5)
    # Control: a server allowing fewer pings sends GOAWAY (too_many_pings) and the stream ends.
    with running(make_settings(models_dir, grpc_min_ping_interval_ms=5000)) as run:
        assert not _idle_stream_survives(run.grpc_target, ping_ms=1000, idle_s=3.5)
