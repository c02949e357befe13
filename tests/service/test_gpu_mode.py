"""The GPU batching mode run on the CPU: batches, I/O binding and ranking on the decode pool answer what the
model answers, over HTTP and gRPC at once, on a real service."""

from __future__ import annotations

from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import grpc
import httpx
import pytest
from service_testlib import (
    Running,
    assert_same_grasps,
    camera_frame,
    encode,
    make_settings,
    read_rgb,
    reference_grasps,
    running,
)

from grasp.framing import DEFAULT_SCALE
from grasp_rpc.v1 import grasp_pb2, grasp_pb2_grpc

CONCURRENT = 8
TIMEOUT_S = 60.0


@pytest.fixture(scope="module")
def batched(models_dir: Path) -> Iterator[Running]:
    settings = make_settings(models_dir, sessions=1, max_batch=CONCURRENT, max_wait_ms=50, io_binding=True,
                             postprocess="pool", queue_size=32)
    with running(settings) as run:
        yield run


def test_batched_io_bound_pool_ranked_answers_match_the_model(batched, models_dir, cornell_images):
    paths = (cornell_images * CONCURRENT)[:CONCURRENT]
    frame = camera_frame()
    png = encode(frame, "PNG")

    def http_one(path: Path) -> list[dict]:
        r = httpx.post(f"{batched.url}/grasps", content=path.read_bytes(), params={"scale": 1, "top_k": 5},
                       headers={"Content-Type": "image/jpeg"}, timeout=TIMEOUT_S)
        assert r.status_code == 200, r.text
        return r.json()["grasps"]

    def grpc_one(_: int) -> grasp_pb2.GraspResult:
        with grpc.insecure_channel(batched.grpc_target) as channel:
            return grasp_pb2_grpc.GraspDetectorStub(channel).Detect(grasp_pb2.Frame(image=png, top_k=5),
                                                                     timeout=TIMEOUT_S)

    batches_before = batched.metric("grasp_batch_size_count", model="multigrasp")
    images_before = batched.metric("grasp_batch_size_sum", model="multigrasp")
    with ThreadPoolExecutor(2 * CONCURRENT) as pool:
        http_futures = [pool.submit(http_one, p) for p in paths]
        grpc_futures = [pool.submit(grpc_one, i) for i in range(CONCURRENT)]
        http_answers = [f.result(TIMEOUT_S) for f in http_futures]
        grpc_answers = [f.result(TIMEOUT_S) for f in grpc_futures]
    for path, grasps in zip(paths, http_answers, strict=True):
        assert_same_grasps(grasps, reference_grasps(models_dir, "multi", read_rgb(path), 1.0, top_k=5))
    want = reference_grasps(models_dir, "multi", frame, DEFAULT_SCALE, 5)
    for result in grpc_answers:
        assert not result.HasField("error")
        got = [{"center": [g.center.x, g.center.y], "width": g.width, "height": g.height, "angle": g.angle,
                "score": g.score, "corners": [[p.x, p.y] for p in g.corners]} for g in result.grasps]
        assert_same_grasps(got, want)
    batches = batched.metric("grasp_batch_size_count", model="multigrasp") - batches_before
    images = batched.metric("grasp_batch_size_sum", model="multigrasp") - images_before
    assert images == 2 * CONCURRENT and batches < images  # requests really shared batches
    assert batched.service.pipeline.in_flight == 0


def test_the_mode_is_shown_in_the_model_metadata(batched):
    meta = httpx.get(f"{batched.url}/v2/models/multi", timeout=TIMEOUT_S).json()
    assert meta["execution"]["io_binding"] is True and meta["execution"]["provider"] == "cpu"
