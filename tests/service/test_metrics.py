"""Prometheus metrics at /metrics: names with units, fine buckets, and every series moving with traffic."""

from __future__ import annotations

import grpc
from prometheus_client.parser import text_string_to_metric_families
from service_testlib import camera_frame, encode

from grasp_rpc.v1 import grasp_pb2, grasp_pb2_grpc
from service.metrics import LATENCY_BUCKETS_S, STAGES

FAMILIES = {
    "grasp_request_duration_seconds": "histogram",
    "grasp_stage_duration_seconds": "histogram",
    "grasp_batch_size": "histogram",
    "grasp_queue_depth": "gauge",
    "grasp_in_flight_requests": "gauge",
    "grasp_rejections": "counter",
    "grasp_stream_frames": "counter",
    "grasp_ready": "gauge",
    "grasp_model_info": "gauge",  # an Info metric in the text format
    "grasp_connections_closed": "counter",
    "grasp_open_connections": "gauge",
    "grasp_connection_budget": "gauge",
}


def _scrape(http) -> dict[tuple[str, tuple], float]:
    r = http.get("/metrics")
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/plain")
    samples = {}
    for family in text_string_to_metric_families(r.text):
        for s in family.samples:
            samples[(s.name, tuple(sorted(s.labels.items())))] = s.value
    return samples


def _get(samples, name: str, **labels) -> float:
    return samples.get((name, tuple(sorted(labels.items()))), 0.0)


def test_families_types_and_buckets(http):
    r = http.get("/metrics")
    families = {f.name: f.type for f in text_string_to_metric_families(r.text)}
    for name, kind in FAMILIES.items():
        assert families.get(name) == kind, (name, families.get(name))
    below_50ms = [b for b in LATENCY_BUCKETS_S if b <= 0.05]
    assert len(below_50ms) >= 10 and min(below_50ms) <= 0.001


def test_metrics_move_with_traffic(http, svc):
    before = _scrape(http)
    data = encode(camera_frame())
    assert http.post("/grasps", content=data, headers={"Content-Type": "image/jpeg"}).status_code == 200
    assert http.post("/grasps", content=b"x", headers={"Content-Type": "text/plain"}).status_code == 415
    with grpc.insecure_channel(svc.grpc_target) as channel:
        stub = grasp_pb2_grpc.GraspDetectorStub(channel)
        stub.Detect(grasp_pb2.Frame(image=data), timeout=30)
        list(stub.DetectStream(iter([grasp_pb2.Frame(frame_id=1, image=data)]), timeout=30))
    after = _scrape(http)

    def moved(name: str, by: float = 1, **labels) -> None:
        delta = _get(after, name, **labels) - _get(before, name, **labels)
        assert delta >= by, (name, labels, delta)

    moved("grasp_request_duration_seconds_count", protocol="http", route="/grasps", status="200")
    moved("grasp_request_duration_seconds_count", protocol="http", route="/grasps", status="415")
    moved("grasp_request_duration_seconds_count", protocol="grpc", route="/grasp.v1.GraspDetector/Detect",
          status="OK")
    moved("grasp_request_duration_seconds_count", protocol="grpc",
          route="/grasp.v1.GraspDetector/DetectStream", status="OK")
    for stage in STAGES:
        moved("grasp_stage_duration_seconds_count", by=3, stage=stage, model="multigrasp")
    moved("grasp_batch_size_count", by=3, model="multigrasp")
    moved("grasp_rejections_total", reason="unsupported_media_type")
    for outcome in ("received", "processed"):
        moved("grasp_stream_frames_total", outcome=outcome)
    assert _get(after, "grasp_ready") == 1
    assert _get(after, "grasp_in_flight_requests") == 0
    info = svc.service.engine.runner("multi").info
    assert any(name == "grasp_model_info" and ("model", "multigrasp") in labels and
               ("version", info.version) in labels and ("provider", "cpu") in labels and ("device", "cpu") in labels
               and ("precision", "fp32") in labels for name, labels in after)


def test_no_created_series(http):
    """prometheus_client's ``*_created`` timestamps would double the series count for nothing."""
    data = encode(camera_frame())
    assert http.post("/grasps", content=data, headers={"Content-Type": "image/jpeg"}).status_code == 200
    text = http.get("/metrics").text
    names = {s.name for f in text_string_to_metric_families(text) for s in f.samples}
    assert "grasp_request_duration_seconds_count" in names and "grasp_rejections_total" in names
    assert not [n for n in names if n.endswith("_created")], sorted(n for n in names if n.endswith("_created"))
    assert "_created" not in text
