"""One detection request from bytes to ranked grasps, shared by the HTTP and gRPC front ends.

decode + frame to network input (decode thread pool) -> engine queue and
session -> ``rank_grasps`` + ``Framing.to_frame`` (in the engine's worker).
The event loop only awaits.  Deadlines are checked before each stage; the
engine drops expired jobs before compute.
"""

from __future__ import annotations

import asyncio
import contextlib
import io
import time
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from functools import partial
from typing import Any, TypeVar

import numpy as np
from PIL import Image

from grasp.framing import Framing, frame_to_input
from grasp.objdet_post import DEFAULT_CONF, Letterbox, ObjectBoxes, decode_outputs, letterbox
from grasp.objects import DEFAULT_RULE, RULES, ObjectQuery, UnknownObjectError, select_object_grasps
from grasp.postprocess import grasps_to_json, rank_grasps
from service.engine import DETECTOR, Engine, ModelInfo, RunStats
from service.errors import ErrorKind, ServiceError
from service.images import decode_image
from service.metrics import Metrics
from service.settings import Settings

MS = 1000.0
T = TypeVar("T")
MAX_SCALE = 16.0  # network px per frame px; beyond this a request is surely a mistake
WARMUP_WIDTH, WARMUP_HEIGHT = 640, 480  # a camera frame


def synthetic_jpeg(width: int, height: int, seed: int = 0) -> bytes:
    """A noisy JPEG of ``width`` x ``height`` (warm-up input)."""
    rgb = np.random.default_rng(seed).integers(0, 256, (height, width, 3), dtype=np.uint8)
    buf = io.BytesIO()
    Image.fromarray(rgb).save(buf, format="JPEG")
    return buf.getvalue()


@dataclass(frozen=True)
class Params:
    """Validated request parameters."""

    model: ModelInfo
    top_k: int
    min_score: float
    scale: float


@dataclass(frozen=True)
class Timing:
    """Milliseconds per stage; ``decode`` includes framing the network input."""

    decode: float
    queue: float
    inference: float
    postprocess: float
    total: float


@dataclass(frozen=True)
class Detection:
    """Ranked grasps in frame pixels: rects (N, 5), scores (N,), best first."""

    model: ModelInfo
    width: int
    height: int
    rects: np.ndarray
    scores: np.ndarray
    timing: Timing
    frame: np.ndarray  # the decoded RGB frame (H, W, 3), for rendering

    def to_json(self) -> dict:
        """The ``POST /grasps`` response body."""
        return {
            "model": self.model.alias,
            "model_version": self.model.version,
            "image": {"width": self.width, "height": self.height},
            "grasps": grasps_to_json(self.rects, self.scores),
            "timing_ms": {k: round(v, 3) for k, v in vars(self.timing).items()},
        }


@dataclass(frozen=True)
class ObjectDetection:
    """Grasps on the detected instances of the requested object (``POST /grasps?object=``)."""

    grasps: Detection  # all ranked grasps of the frame (the candidates)
    detector: ModelInfo
    query: ObjectQuery
    top_k: int
    detect_ms: float

    def to_json(self) -> dict:
        """The response body: ``found``, ``objects`` (instances by confidence), grasps tagged with their object."""
        body = self.grasps.to_json()
        q = self.query.to_json()
        per_instance: dict[int, int] = {}
        grasps = []
        for g in q["grasps"]:  # at most top_k grasps per instance, in rule order
            key = id(g["object"])
            if per_instance.get(key, 0) < self.top_k:
                per_instance[key] = per_instance.get(key, 0) + 1
                grasps.append(g)
        body.update({
            "object": q["object"], "found": q["found"], "rule": q["rule"], "message": q["message"],
            "objects": q["objects"], "grasps": grasps, "detector": self.detector.alias,
            "detector_version": self.detector.version,
        })
        body["timing_ms"]["detect_objects"] = round(self.detect_ms, 3)
        return body


@dataclass(frozen=True)
class _Decoded:
    detections: ObjectBoxes
    stats: RunStats
    seconds: float


@dataclass(frozen=True)
class _Prepared:
    frame: np.ndarray
    net: np.ndarray
    framing: Framing
    seconds: float


@dataclass(frozen=True)
class _Ranked:
    rects: np.ndarray
    scores: np.ndarray
    stats: RunStats
    seconds: float


class Detector:
    """Validation, admission, deadlines and the stages of a request."""

    def __init__(self, engine: Engine, settings: Settings, metrics: Metrics) -> None:
        self.engine = engine
        self.settings = settings
        self.metrics = metrics
        self.warm = False  # set by warm_up(), after the engine has started
        self.draining = False
        metrics.in_flight.set_function(lambda: self.in_flight)
        self._pool = ThreadPoolExecutor(settings.decode_threads, thread_name_prefix="decode")

    @property
    def ready(self) -> bool:
        return self.warm and not self.draining

    @property
    def in_flight(self) -> int:
        """Admitted requests not yet answered, over all models."""
        return sum(r.admitted for r in self.engine.runners.values())

    def params(self, model: str | None, top_k: int | None, min_score: float | None,
               scale: float | None) -> Params:
        """Validate request parameters (INVALID_ARGUMENT naming the bad one); None means the default."""
        info = self.engine.runner(model or self.settings.default_model).info
        if info.kind == DETECTOR:
            raise ServiceError(ErrorKind.INVALID_ARGUMENT, f"{info.alias!r} is an object detector, not a grasp "
                               "model; ask for grasps on an object with ?object=NAME")
        top_k = self.settings.default_top_k if top_k is None else top_k
        if not 1 <= top_k <= self.settings.max_top_k:
            raise ServiceError(ErrorKind.INVALID_ARGUMENT,
                               f"top_k must be in 1..{self.settings.max_top_k}, got {top_k}")
        min_score = 0.0 if min_score is None else min_score
        if not 0.0 <= min_score <= 1.0:
            raise ServiceError(ErrorKind.INVALID_ARGUMENT, f"min_score must be in [0, 1], got {min_score}")
        if scale is None:
            scale = self.settings.default_scale or info.object_scale
        if not 0 < scale <= MAX_SCALE:
            raise ServiceError(ErrorKind.INVALID_ARGUMENT, f"scale must be in (0, {MAX_SCALE}], got {scale}")
        return Params(info, top_k, min_score, scale)

    def deadline(self, started: float, budget_ms: float | None) -> float:
        """Absolute ``time.monotonic()`` deadline: the client's budget, capped by the request timeout."""
        budget = self.settings.request_timeout_ms if budget_ms is None else budget_ms
        if not budget > 0:
            raise ServiceError(ErrorKind.DEADLINE_EXCEEDED, f"deadline of {budget} ms has already passed")
        return started + min(budget, self.settings.request_timeout_ms) / MS

    @contextlib.contextmanager
    def admit(self, params: Params) -> Iterator[None]:
        """Admit one request (NOT_READY while loading or draining, QUEUE_FULL at capacity)."""
        if not self.ready:
            raise ServiceError(ErrorKind.NOT_READY, "draining: the server is shutting down" if self.draining
                               else "not ready: the models are loading", retry_after_s=1)
        with self.engine.runner(params.model.name).admit():
            yield

    def _prepare(self, data: bytes, params: Params) -> _Prepared:
        t0 = time.monotonic()
        frame = decode_image(data, self.settings.max_pixels)
        net, framing = frame_to_input(frame, params.model.input_size, params.scale)
        return _Prepared(frame, net, framing, time.monotonic() - t0)

    @staticmethod
    def _rank(params: Params, framing: Framing, rects: np.ndarray, scores: np.ndarray,
              stats: RunStats) -> _Ranked:
        """Runs in the engine's worker: NMS in network pixels, then back to frame pixels."""
        t0 = time.monotonic()
        ranked = rank_grasps(rects, scores, top_k=params.top_k, min_score=params.min_score)
        return _Ranked(framing.to_frame(ranked.rects), ranked.scores, stats, time.monotonic() - t0)

    @staticmethod
    def _check(deadline: float, stage: str) -> None:
        if time.monotonic() >= deadline:
            raise ServiceError(ErrorKind.DEADLINE_EXCEEDED, f"deadline passed before {stage}")

    async def detect(self, data: bytes, params: Params, deadline: float, started: float) -> Detection:
        """Decode, infer and rank one image (call inside :meth:`admit`)."""
        self._check(deadline, "decoding")
        prep = await self.run_in_pool(self._prepare, data, params)
        self._check(deadline, "inference")
        runner = self.engine.runner(params.model.name)
        future = runner.submit(prep.net, deadline, partial(self._rank, params, prep.framing))
        try:
            async with asyncio.timeout(deadline - time.monotonic()):
                ranked: _Ranked = await asyncio.wrap_future(future)
        except TimeoutError:
            raise ServiceError(ErrorKind.DEADLINE_EXCEEDED, "deadline passed during inference") from None
        name = params.model.name
        self.metrics.stage_seconds.labels("decode", name).observe(prep.seconds)
        self.metrics.stage_seconds.labels("postprocess", name).observe(ranked.seconds)
        timing = Timing(decode=prep.seconds * MS, queue=ranked.stats.queue_s * MS,
                        inference=ranked.stats.inference_s * MS, postprocess=ranked.seconds * MS,
                        total=(time.monotonic() - started) * MS)
        h, w = prep.frame.shape[:2]
        return Detection(params.model, w, h, ranked.rects, ranked.scores, timing, prep.frame)

    async def warm_up(self, width: int = WARMUP_WIDTH, height: int = WARMUP_HEIGHT) -> None:
        """One synthetic JPEG per model through every stage (decoder, resize, NMS first-call costs)."""
        data = synthetic_jpeg(width, height)
        for info in self.engine.grasp_models.values():
            started = time.monotonic()
            params = self.params(info.name, None, None, None)
            await self.detect(data, params, self.deadline(started, None), started)
        if self.engine.detectors and self.engine.grasp_models:
            started = time.monotonic()
            params = self.params(None, None, None, None)
            await self.detect_object(data, params, self.object_classes[0], DEFAULT_RULE,
                                     self.deadline(started, None), started)
        self.warm = True

    # --- object-conditioned grasping ---
    @property
    def object_detector(self) -> ModelInfo | None:
        """The detector serving ``?object=`` (the first loaded), None when there is none."""
        return next(iter(self.engine.detectors.values()), None)

    @property
    def object_classes(self) -> tuple[str, ...]:
        det = self.object_detector
        return det.detector.classes if det is not None and det.detector is not None else ()

    def object_request(self, name: str, rule: str | None) -> tuple[ModelInfo, str]:
        """Validate ``object`` and ``rule`` (INVALID_ARGUMENT naming the problem) before any work."""
        det = self.object_detector
        if det is None:
            raise ServiceError(ErrorKind.INVALID_ARGUMENT, "no object detector is loaded (put one, e.g. "
                               "objdet.onnx or an Ultralytics YOLO export, in the models folder)")
        rule = rule or DEFAULT_RULE
        if rule not in RULES:
            raise ServiceError(ErrorKind.INVALID_ARGUMENT, f"rule must be one of {list(RULES)}, got {rule!r}")
        if name not in self.object_classes:
            raise ServiceError(ErrorKind.INVALID_ARGUMENT, str(UnknownObjectError(name, self.object_classes)))
        return det, rule

    @contextlib.contextmanager
    def admit_object(self, params: Params, detector: ModelInfo) -> Iterator[None]:
        """Admit one object request: in the grasp model's and the detector's pipelines."""
        with self.admit(params), self.engine.runner(detector.name).admit():
            yield

    def _prepare_object(self, data: bytes, params: Params, size: int) -> tuple[_Prepared, np.ndarray, Letterbox]:
        prep = self._prepare(data, params)
        t0 = time.monotonic()
        img, lb = letterbox(prep.frame, size)
        return _Prepared(prep.frame, prep.net, prep.framing, prep.seconds + time.monotonic() - t0), img, lb

    @staticmethod
    def _decode(info: ModelInfo, lb: Letterbox, *row: Any) -> _Decoded:
        """Runs in the detector's worker: decoding + class-aware NMS, boxes back to frame pixels."""
        *outs, stats = row
        t0 = time.monotonic()
        assert info.detector is not None
        names = info.output_names
        dets = decode_outputs({n: o[None] for n, o in zip(names, outs, strict=True)}, info.detector,
                              conf=DEFAULT_CONF).mapped(lb)
        return _Decoded(dets, stats, time.monotonic() - t0)

    async def detect_object(self, data: bytes, params: Params, name: str, rule: str, deadline: float,
                            started: float) -> ObjectDetection:
        """Grasps and objects of one image (both networks queued at once), then the grasps on ``name``."""
        det_info, rule = self.object_request(name, rule)
        self._check(deadline, "decoding")
        prep, img, lb = await self.run_in_pool(self._prepare_object, data, params, det_info.input_size)
        self._check(deadline, "inference")
        # rank many candidates: the grasps on the object need not be among the frame's top_k
        wide = Params(params.model, self.settings.max_top_k, params.min_score, params.scale)
        g_future = self.engine.runner(params.model.name).submit(prep.net, deadline,
                                                               partial(self._rank, wide, prep.framing))
        d_future = self.engine.runner(det_info.name).submit(img, deadline, partial(self._decode, det_info, lb))
        try:
            async with asyncio.timeout(deadline - time.monotonic()):
                ranked, decoded = await asyncio.gather(asyncio.wrap_future(g_future), asyncio.wrap_future(d_future))
        except TimeoutError:
            raise ServiceError(ErrorKind.DEADLINE_EXCEEDED, "deadline passed during inference") from None
        t0 = time.monotonic()
        query = select_object_grasps(decoded.detections, ranked.rects, ranked.scores, name, rule)
        select_s = time.monotonic() - t0
        gname = params.model.name
        self.metrics.stage_seconds.labels("decode", gname).observe(prep.seconds)
        self.metrics.stage_seconds.labels("postprocess", gname).observe(ranked.seconds)
        self.metrics.stage_seconds.labels("postprocess", det_info.name).observe(decoded.seconds + select_s)
        self.metrics.object_requests.labels(name, str(query.found).lower()).inc()
        timing = Timing(decode=prep.seconds * MS, queue=max(ranked.stats.queue_s, decoded.stats.queue_s) * MS,
                        inference=max(ranked.stats.inference_s, decoded.stats.inference_s) * MS,
                        postprocess=(ranked.seconds + decoded.seconds + select_s) * MS,
                        total=(time.monotonic() - started) * MS)
        h, w = prep.frame.shape[:2]
        grasps = Detection(params.model, w, h, ranked.rects, ranked.scores, timing, prep.frame)
        detect_ms = (decoded.stats.queue_s + decoded.stats.inference_s + decoded.seconds) * MS
        return ObjectDetection(grasps, det_info, query, params.top_k, detect_ms)

    async def run_in_pool(self, fn: Callable[..., T], *args: Any) -> T:
        """Run CPU work (decoding, drawing) on the decode threads, off the event loop."""
        return await asyncio.get_running_loop().run_in_executor(self._pool, fn, *args)

    async def drained(self, timeout_s: float, poll_s: float = 0.02) -> bool:
        """Wait until no request is in flight (True) or ``timeout_s`` passed (False)."""
        end = time.monotonic() + timeout_s
        while self.in_flight and time.monotonic() < end:
            await asyncio.sleep(poll_s)
        return not self.in_flight

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)
