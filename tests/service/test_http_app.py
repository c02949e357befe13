"""The HTTP API on a real server over loopback: results, every bad input, limits, health, draining."""

from __future__ import annotations

import asyncio
import struct
import threading
import time
import zlib
from collections.abc import Iterator
from pathlib import Path

import httpx
import numpy as np
import pytest
from PIL import Image
from service_testlib import (
    Running,
    assert_same_grasps,
    camera_frame,
    encode,
    make_settings,
    read_rgb,
    reference_grasps,
    running,
    wait_until_async,
)

from grasp.framing import DEFAULT_SCALE
from service.app import Service

RESPONSE_KEYS = {"model", "model_version", "image", "grasps", "timing_ms"}
TIMING_KEYS = {"decode", "queue", "inference", "postprocess", "total"}
GRASP_KEYS = {"center", "width", "height", "angle", "score", "corners"}
SMALL_BODY_LIMIT = 64 * 1024
SMALL_PIXEL_LIMIT = 1_000_000
BOMB_SIDE = 30_000  # 900 MP claimed by the header
NODELAY_PROBES = 9
DELAYED_ACK_S = 0.04


@pytest.fixture(scope="module")
def limited(models_dir: Path) -> Iterator[Running]:
    """A service with small body and pixel limits."""
    settings = make_settings(models_dir, max_body_bytes=SMALL_BODY_LIMIT, max_pixels=SMALL_PIXEL_LIMIT)
    with running(settings) as run:
        yield run


@pytest.fixture()
def lim(limited: Running) -> Iterator[httpx.Client]:
    with httpx.Client(base_url=limited.url, timeout=30) as client:
        yield client


def _post(client: httpx.Client, data: bytes, ctype: str = "image/jpeg", **params) -> httpx.Response:
    return client.post("/grasps", content=data, headers={"Content-Type": ctype}, params=params)


# ---------------------------------------------------------------- results


@pytest.mark.parametrize("model", ["multi", "single"])
def test_grasps_on_cornell_crops_match_the_model(http, svc, models_dir, cornell_images, model):
    for path in cornell_images:
        r = _post(http, path.read_bytes(), model=model, scale=1, top_k=5)
        assert r.status_code == 200, r.text
        body = r.json()
        assert set(body) == RESPONSE_KEYS
        assert body["model"] == model
        assert body["model_version"] == svc.service.engine.runner(model).info.version
        assert body["image"] == {"width": 224, "height": 224}
        assert set(body["timing_ms"]) == TIMING_KEYS
        t = body["timing_ms"]
        assert all(v >= 0 for v in t.values())
        assert t["total"] >= t["decode"] + t["inference"]
        grasps = body["grasps"]
        assert grasps and all(set(g) == GRASP_KEYS for g in grasps)
        scores = [g["score"] for g in grasps]
        assert scores == sorted(scores, reverse=True)
        assert_same_grasps(grasps, reference_grasps(models_dir, model, read_rgb(path), 1.0, top_k=5))


def test_camera_frame_uses_the_model_scale_and_maps_back(http, models_dir):
    frame = camera_frame(640, 480)
    data = encode(frame, "PNG")  # lossless: the reference sees the same pixels
    r = _post(http, data, "image/png", top_k=8)
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["image"] == {"width": 640, "height": 480}
    want = reference_grasps(models_dir, "multi", frame, DEFAULT_SCALE, 8)
    assert_same_grasps(body["grasps"], want)
    centres = np.array([g["center"] for g in body["grasps"]])
    # 224 network px at 0.7 cover the central 320x320 of the frame.
    assert np.all(np.abs(centres - [320, 240]) <= 160 + 1e-6)

    r = _post(http, data, "image/png", top_k=8, scale=0.5)
    assert_same_grasps(r.json()["grasps"], reference_grasps(models_dir, "multi", frame, 0.5, 8))


def test_multipart_upload_equals_raw_body(http, cornell_images):
    data = cornell_images[0].read_bytes()
    raw = _post(http, data, scale=1).json()
    form = http.post("/grasps", params={"scale": 1}, files={"image": ("x.jpg", data, "image/jpeg")}).json()
    untyped = http.post("/grasps", params={"scale": 1},
                        files={"image": ("x", data, "application/octet-stream")}).json()
    assert form["grasps"] == raw["grasps"] == untyped["grasps"]


def test_top_k_and_min_score(http, cornell_images):
    data = cornell_images[1].read_bytes()
    many = _post(http, data, scale=1, top_k=20).json()["grasps"]
    assert len(many) > 2
    assert _post(http, data, scale=1, top_k=2).json()["grasps"] == many[:2]
    threshold = many[len(many) // 2]["score"]
    kept = _post(http, data, scale=1, top_k=20, min_score=threshold).json()["grasps"]
    assert kept and all(g["score"] >= threshold for g in kept)
    assert len(kept) < len(many)


# ---------------------------------------------------------------- image kinds


def test_grayscale_rgba_and_16_bit_png_are_served(http, models_dir):
    rgb = camera_frame(320, 240, seed=3)
    gray = rgb.mean(axis=2).astype(np.uint8)
    rgba = np.dstack([rgb, np.full(rgb.shape[:2], 255, np.uint8)])
    gray16 = gray.astype(np.uint16) * 257  # high byte == the 8-bit image
    for arr in (gray, rgba, gray16):
        r = _post(http, encode(arr, "PNG"), "image/png", top_k=3)
        assert r.status_code == 200, r.text
        assert r.json()["image"] == {"width": 320, "height": 240}
    want_gray = reference_grasps(models_dir, "multi", np.dstack([gray] * 3), DEFAULT_SCALE, 3)
    assert_same_grasps(_post(http, encode(gray16, "PNG"), "image/png", top_k=3).json()["grasps"], want_gray)
    want_rgb = reference_grasps(models_dir, "multi", rgb, DEFAULT_SCALE, 3)
    assert_same_grasps(_post(http, encode(rgba, "PNG"), "image/png", top_k=3).json()["grasps"], want_rgb)


def test_exif_rotated_jpeg_is_served_upright(http):
    rgb = camera_frame(320, 200, seed=5)
    exif = Image.Exif()
    exif[0x0112] = 6  # stored landscape, shown rotated 90 degrees clockwise
    r = _post(http, encode(rgb, "JPEG", exif=exif.tobytes()), top_k=3)
    assert r.status_code == 200, r.text
    assert r.json()["image"] == {"width": 200, "height": 320}


# ---------------------------------------------------------------- bad input


def _bomb_png(width: int, height: int) -> bytes:
    """A PNG whose header claims width x height; only a sliver of pixel data follows."""

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(bytes(1000)))
            + chunk(b"IEND", b""))


def _bomb_jpeg(side: int) -> bytes:
    """A small real JPEG whose frame header (SOF0) is patched to claim side x side pixels."""
    data = bytearray(encode(camera_frame(64, 48)))
    sof = data.index(b"\xff\xc0")
    data[sof + 5:sof + 9] = struct.pack(">HH", side, side)
    return bytes(data)


def _jpeg() -> bytes:
    return encode(camera_frame(64, 48))


def _png() -> bytes:
    return encode(camera_frame(64, 48), "PNG")


BAD_INPUTS = [
    # (name, body, content type, params, status, code, words in the message)
    ("text", b"hello", "text/plain", {}, 415, "unsupported_media_type", "text/plain"),
    ("no type", _jpeg(), "", {}, 415, "unsupported_media_type", "image/jpeg"),
    ("gif", b"GIF89a", "image/gif", {}, 415, "unsupported_media_type", "image/gif"),
    ("empty", b"", "image/jpeg", {}, 400, "bad_image", "empty"),
    ("garbage", bytes(range(256)) * 4, "image/jpeg", {}, 400, "bad_image", "not a JPEG or PNG"),
    ("truncated jpeg", _jpeg()[: len(_jpeg()) // 2], "image/jpeg", {}, 400, "bad_image", "truncated"),
    ("truncated png", _png()[: len(_png()) // 2], "image/png", {}, 400, "bad_image", "truncated"),
    ("png bomb", _bomb_png(BOMB_SIDE, BOMB_SIDE), "image/png", {}, 413, "too_many_pixels", "900000000"),
    ("jpeg bomb", _bomb_jpeg(BOMB_SIDE), "image/jpeg", {}, 413, "too_many_pixels", "over the limit"),
    ("big body", bytes(SMALL_BODY_LIMIT + 1), "image/jpeg", {}, 413, "body_too_large", "limit"),
    ("bad model", _jpeg(), "image/jpeg", {"model": "huge"}, 422, "invalid_argument", "huge"),
    ("top_k 0", _jpeg(), "image/jpeg", {"top_k": 0}, 422, "invalid_argument", "top_k"),
    ("top_k big", _jpeg(), "image/jpeg", {"top_k": 10_000}, 422, "invalid_argument", "top_k"),
    ("top_k text", _jpeg(), "image/jpeg", {"top_k": "five"}, 422, "invalid_argument", "top_k"),
    ("min_score", _jpeg(), "image/jpeg", {"min_score": 2}, 422, "invalid_argument", "min_score"),
    ("scale", _jpeg(), "image/jpeg", {"scale": -1}, 422, "invalid_argument", "scale"),
    ("scale 0", _jpeg(), "image/jpeg", {"scale": 0}, 422, "invalid_argument", "scale"),
]


@pytest.mark.parametrize("name, body, ctype, params, status, code, words", BAD_INPUTS,
                         ids=[b[0] for b in BAD_INPUTS])
def test_bad_input_gets_a_clear_error(lim, name, body, ctype, params, status, code, words):
    headers = {"Content-Type": ctype} if ctype else {}
    r = lim.post("/grasps", content=body, headers=headers, params=params)
    assert r.status_code == status, r.text
    err = r.json()["error"]
    assert err["code"] == code
    assert words in err["message"], err["message"]


def test_chunked_body_over_the_limit_is_refused_while_streaming(lim):
    def chunks() -> Iterator[bytes]:
        for _ in range(4):
            yield bytes(SMALL_BODY_LIMIT // 2)

    r = lim.post("/grasps", content=chunks(), headers={"Content-Type": "image/jpeg"})
    assert r.status_code == 413
    assert r.json()["error"]["code"] == "body_too_large"


def test_multipart_without_image_field_is_400(lim):
    r = lim.post("/grasps", files={"picture": ("x.jpg", _jpeg(), "image/jpeg")})
    assert r.status_code == 400
    assert "'image'" in r.json()["error"]["message"]
    r = lim.post("/grasps", files={"image": ("x.txt", b"hi", "text/plain")})
    assert r.status_code == 415


def test_expired_deadline_is_504(http):
    r = http.post("/grasps", content=_jpeg(), headers={"Content-Type": "image/jpeg", "X-Deadline-Ms": "0"})
    assert r.status_code == 504
    assert r.json()["error"]["code"] == "deadline_exceeded"
    r = http.post("/grasps", content=_jpeg(), headers={"Content-Type": "image/jpeg", "X-Deadline-Ms": "soon"})
    assert r.status_code == 422


def test_server_keeps_serving_and_leaks_nothing_after_bad_input(lim, limited):
    for _, body, ctype, params, *_ in BAD_INPUTS:
        lim.post("/grasps", content=body, headers={"Content-Type": ctype} if ctype else {}, params=params)
    r = _post(lim, _jpeg())
    assert r.status_code == 200
    assert limited.metric("grasp_in_flight_requests") == 0
    assert limited.service.pipeline.in_flight == 0
    for runner in limited.service.engine.runners.values():
        assert limited.metric("grasp_queue_depth", model=runner.info.name) == 0
        assert runner.admitted == 0


# ---------------------------------------------------------------- health and metadata


def test_health_and_model_metadata(http, svc):
    assert http.get("/v2/health/live").json() == {"live": True}
    r = http.get("/v2/health/ready")
    assert r.status_code == 200 and r.json() == {"ready": True}
    meta = http.get("/v2/models/multi").json()
    assert meta == http.get("/v2/models/multigrasp").json()
    info = svc.service.engine.runner("multi").info
    assert meta["name"] == "multigrasp" and meta["versions"] == [info.version]
    assert meta["inputs"] == [{"name": "image", "datatype": "FP32", "shape": [-1, 3, info.input_size,
                                                                              info.input_size]}]
    outputs = {o["name"]: o for o in meta["outputs"]}
    assert outputs["rects"]["shape"][-1] in (5, -1) and outputs["scores"]["datatype"] == "FP32"
    assert meta["parameters"]["object_scale"] == str(info.object_scale)
    assert meta["execution"] == {"provider": "cpu", "device": "cpu", "precision": "fp32", "io_binding": False,
                                 "onnxruntime_providers": ["CPUExecutionProvider"]}
    assert http.get("/v2/models/single/ready").json() == {"name": "singlegrasp", "ready": True}
    r = http.get("/v2/models/nope")
    assert r.status_code == 404 and r.json()["error"]["code"] == "not_found"
    models = set(http.get("/v2").json()["models"])
    assert models >= {"multigrasp", "singlegrasp"} and models == set(svc.service.engine.models)


def test_keep_alive_responses_are_not_held_back(http):
    # Without TCP_NODELAY a response written in two parts waits for the client's delayed ACK (~40 ms).
    times = []
    for _ in range(NODELAY_PROBES):
        t0 = time.perf_counter()
        assert http.get("/v2/health/live").status_code == 200
        times.append(time.perf_counter() - t0)
    assert np.median(times) < DELAYED_ACK_S / 2, f"median {np.median(times) * 1000:.1f} ms"


def test_openapi_docs(http):
    assert http.get("/docs").status_code == 200
    spec = http.get("/openapi.json").json()
    body = spec["paths"]["/grasps"]["post"]["requestBody"]["content"]
    assert {"image/jpeg", "image/png", "multipart/form-data"} <= set(body)
    params = {p["name"] for p in spec["paths"]["/grasps"]["post"]["parameters"]}
    assert {"model", "top_k", "min_score", "scale", "X-Deadline-Ms"} <= params


# ---------------------------------------------------------------- load, deadlines, draining


async def _burst(url: str, n: int, headers: dict | None = None) -> list[httpx.Response]:
    data = encode(camera_frame(640, 480))
    limits = httpx.Limits(max_connections=n + 4)
    async with httpx.AsyncClient(base_url=url, timeout=60, limits=limits) as client:
        return await asyncio.gather(*[
            client.post("/grasps", content=data, headers={"Content-Type": "image/jpeg", **(headers or {})})
            for _ in range(n)])


def test_overload_gives_429_with_retry_after_while_health_stays_green(slow_models_dir):
    n = 24
    with running(make_settings(slow_models_dir, sessions=1, queue_size=2)) as run:
        health: list[int] = []
        stop = threading.Event()

        def probe() -> None:
            with httpx.Client(base_url=run.url, timeout=10) as c:
                while not stop.is_set():
                    health.append(c.get("/v2/health/ready").status_code)
                    health.append(c.get("/v2/health/live").status_code)

        prober = threading.Thread(target=probe)
        prober.start()
        try:
            responses = asyncio.run(_burst(run.url, n))
        finally:
            stop.set()
            prober.join()
        codes = [r.status_code for r in responses]
        assert set(codes) == {200, 429}, codes
        for r in responses:
            if r.status_code == 429:
                assert int(r.headers["Retry-After"]) >= 1
                assert r.json()["error"]["code"] == "queue_full"
        assert health and set(health) == {200}
        assert run.metric("grasp_rejections_total", reason="queue_full") == codes.count(429)
        capacity = run.service.engine.runner("multi").capacity
        assert codes.count(200) >= capacity


def test_expired_requests_are_dropped_before_compute(slow_models_dir):
    with running(make_settings(slow_models_dir, sessions=1, queue_size=8)) as run:
        batches = "grasp_batch_size_count"
        before = run.metric(batches, model="multigrasp")

        async def scenario() -> tuple[list[httpx.Response], list[httpx.Response]]:
            busy = asyncio.ensure_future(_burst(run.url, 4))
            await asyncio.sleep(0.05)  # the session is busy and the queue holds the rest
            late = await _burst(run.url, 3, {"X-Deadline-Ms": "10"})
            return await busy, late

        busy, late = asyncio.run(scenario())
        assert [r.status_code for r in busy] == [200] * 4
        assert [r.status_code for r in late] == [504] * 3
        assert all(r.json()["error"]["code"] == "deadline_exceeded" for r in late)
        assert run.metric(batches, model="multigrasp") - before == 4  # the late ones never ran
        assert run.metric("grasp_rejections_total", reason="deadline_exceeded") == 3


def test_not_ready_while_loading_is_503(slow_models_dir):
    # A long warm-up (about 1 s here) keeps the service loading while we look.
    settings = make_settings(slow_models_dir, sessions=1, warmup_runs=12)
    service = Service(settings)
    thread = threading.Thread(target=service.serve, args=(False,), daemon=True)
    thread.start()
    try:
        assert service.listening.wait(30)
        with httpx.Client(base_url=f"http://127.0.0.1:{service.http_port}", timeout=10) as c:
            assert c.get("/v2/health/live").status_code == 200
            r = c.get("/v2/health/ready")
            assert r.status_code == 503 and r.json() == {"ready": False}
            r = _post(c, _jpeg())
            assert r.status_code == 503
            assert r.json()["error"]["code"] == "not_ready" and "loading" in r.json()["error"]["message"]
            assert r.headers["Retry-After"] == "1"
    finally:
        service.request_stop()
        thread.join(30)


def test_draining_refuses_new_work_and_finishes_in_flight(slow_models_dir):
    with running(make_settings(slow_models_dir, sessions=1, queue_size=8)) as run:
        async def scenario() -> tuple[list[httpx.Response], httpx.Response, httpx.Response]:
            in_flight = asyncio.ensure_future(_burst(run.url, 5))
            await wait_until_async(lambda: run.service.pipeline.in_flight >= 2, "requests in flight")
            admitted.append(run.service.pipeline.in_flight)
            run.service.request_stop()
            async with httpx.AsyncClient(base_url=run.url, timeout=10) as c:
                await wait_until_async(lambda: run.service.pipeline.draining, "draining")
                ready = await c.get("/v2/health/ready")
                refused = await c.post("/grasps", content=_jpeg(), headers={"Content-Type": "image/jpeg"})
            return await in_flight, ready, refused

        admitted: list[int] = []
        done, ready, refused = asyncio.run(scenario())
        assert ready.status_code == 503
        assert refused.status_code == 503 and "draining" in refused.json()["error"]["message"]
        codes = [r.status_code for r in done]
        # Everything admitted before the stop finishes; what came after is refused.
        assert codes.count(200) >= admitted[0] and set(codes) <= {200, 503}
        run.thread.join(10)
        assert not run.thread.is_alive()
