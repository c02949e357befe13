"""The request pipeline: one detection request from its parameters to a result, for both front ends.

:meth:`RequestPipeline.handle` is the one sequence the HTTP and gRPC front ends call:
validate the parameters (and the object request) -> deadline -> read the image -> admission ->
decode + frame to network input (decode thread pool) -> engine queue and session ->
``rank_grasps`` + ``Framing.to_frame`` (in the engine's worker, or with ``postprocess = "pool"``
handed from the worker to the decode pool, so a GPU worker is back at its next batch at once) -> the result
(``service.results``).  The event loop only awaits.  Deadlines are checked before each
stage; the engine drops expired jobs before compute.  Access tokens are checked before
this, by the front end (``service.security``: HTTP dependency, gRPC interceptor).
"""

from __future__ import annotations

import asyncio
import contextlib
import io
import time
from collections.abc import Awaitable, Callable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from functools import partial
from typing import Any, TypeVar

import numpy as np
from PIL import Image

from grasp.framing import Framing, frame_to_input
from grasp.objdet_post import Letterbox, ObjectBoxes, decode_outputs, detector_image
from grasp.objects import DEFAULT_RULE, RULES, UnknownObjectError, select_object_grasps
from grasp.postprocess import rank_grasps
from service.engine import DETECTOR, Engine, ModelInfo, RunStats
from service.errors import ErrorKind, ServiceError
from service.images import decode_image
from service.metrics import Metrics
from service.results import Detection, ObjectDetection, Timing
from service.settings import Settings

MS = 1000.0
T = TypeVar("T")
MAX_SCALE = 16.0  # network px per frame px; beyond this a request is surely a mistake
WARMUP_WIDTH, WARMUP_HEIGHT = 640, 480  # a camera frame
RULE_WITHOUT_OBJECT = ("rule {rule!r} applies to object requests only (HTTP ?object=NAME, gRPC "
                       "Frame.object)")

ImageReader = Callable[[], Awaitable[bytes]]


def synthetic_jpeg(width: int, height: int, seed: int = 0) -> bytes:
    """A noisy JPEG of ``width`` x ``height`` (warm-up input)."""
    rgb = np.random.default_rng(seed).integers(0, 256, (height, width, 3), dtype=np.uint8)
    buf = io.BytesIO()
    Image.fromarray(rgb).save(buf, format="JPEG")
    return buf.getvalue()


@dataclass(frozen=True)
class GraspRequest:
    """What one request asks for, as a front end received it; None means the default."""

    model: str | None = None
    top_k: int | None = None
    min_score: float | None = None
    scale: float | None = None
    deadline_ms: float | None = None  # the client's budget (HTTP X-Deadline-Ms, gRPC deadline)
    object: str | None = None
    rule: str | None = None
    stream: bool = False  # a gRPC stream's frame: admitted past the capacity (service.engine)


@dataclass(frozen=True)
class Params:
    """Validated request parameters."""

    model: ModelInfo
    top_k: int
    min_score: float
    scale: float


@dataclass(frozen=True)
class ObjectRequest:
    """A validated object request: the detector serving it, the class and the rule."""

    detector: ModelInfo
    name: str
    rule: str


@dataclass(frozen=True)
class _Decoded:
    boxes: ObjectBoxes
    stats: RunStats
    seconds: float


@dataclass(frozen=True)
class _Prepared:
    frame: np.ndarray
    net: np.ndarray
    framing: Framing
    seconds: float


@dataclass(frozen=True)
class _RankedInFrame:
    """The engine worker's result: ranked grasps already in frame pixels, with the run's stats."""

    rects: np.ndarray
    scores: np.ndarray
    stats: RunStats
    seconds: float


class RequestPipeline:
    """Validation, admission, deadlines and the stages of a request, over one engine."""

    def __init__(self, engine: Engine, settings: Settings, metrics: Metrics) -> None:
        self.engine = engine
        self.settings = settings
        self.metrics = metrics
        self.warm = False  # set by warm_up(), after the engine has started
        self.draining = False
        metrics.in_flight.set_function(lambda: self.in_flight)
        self._pool = ThreadPoolExecutor(settings.decode_threads, thread_name_prefix="decode")
        self._rank_in_pool = settings.postprocess == "pool"

    @property
    def ready(self) -> bool:
        return self.warm and not self.draining

    @property
    def in_flight(self) -> int:
        """Admitted requests not yet answered, over all models."""
        return sum(r.admitted for r in self.engine.runners.values())

    # --- the one entry point ---
    async def handle(self, request: GraspRequest, read: ImageReader,
                     started: float) -> Detection | ObjectDetection:
        """Serve one request: parameters -> deadline -> ``read()`` the image -> admission -> detect.

        ``started``: ``time.monotonic()`` when the request arrived (the deadline and ``timing.total``
        count from it).  Errors are :class:`ServiceError`; the front end reports them.
        """
        params = self.params(request.model, request.top_k, request.min_score, request.scale)
        obj = self.object_request(request.object, request.rule)
        deadline = self.deadline(started, request.deadline_ms)
        data = await read()  # before admission: a slow upload holds its connection, never a place in the queue
        with self.admit(params, obj, reserved=request.stream):
            if obj is None:
                return await self.detect(data, params, deadline, started)
            return await self.detect_object(data, params, obj, deadline, started)

    # --- validation ---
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

    def object_request(self, name: str | None, rule: str | None) -> ObjectRequest | None:
        """Validate ``object`` and ``rule`` (INVALID_ARGUMENT naming the problem) before any work;
        None for a plain request (a rule without an object is an error)."""
        if name is None:
            if rule is not None:
                raise ServiceError(ErrorKind.INVALID_ARGUMENT, RULE_WITHOUT_OBJECT.format(rule=rule))
            return None
        det = self.object_detector
        if det is None:
            raise ServiceError(ErrorKind.INVALID_ARGUMENT, "no object detector is loaded (put one, e.g. "
                               "objdet-v6.onnx or an Ultralytics YOLO export, in the models folder)")
        rule = rule or DEFAULT_RULE
        if rule not in RULES:
            raise ServiceError(ErrorKind.INVALID_ARGUMENT, f"rule must be one of {list(RULES)}, got {rule!r}")
        if name not in self.object_classes:
            raise ServiceError(ErrorKind.INVALID_ARGUMENT, str(UnknownObjectError(name, self.object_classes)))
        return ObjectRequest(det, name, rule)

    def deadline(self, started: float, budget_ms: float | None) -> float:
        """Absolute ``time.monotonic()`` deadline: the client's budget, capped by the request timeout."""
        budget = self.settings.request_timeout_ms if budget_ms is None else budget_ms
        if not budget > 0:
            raise ServiceError(ErrorKind.DEADLINE_EXCEEDED, f"deadline of {budget} ms has already passed")
        return started + min(budget, self.settings.request_timeout_ms) / MS

    @contextlib.contextmanager
    def admit(self, params: Params, obj: ObjectRequest | None = None, reserved: bool = False) -> Iterator[None]:
        """Admit one request (NOT_READY while loading or draining, QUEUE_FULL at capacity unless ``reserved``):
        in the grasp model's pipeline and, for an object request, the detector's too."""
        if not self.ready:
            raise ServiceError(ErrorKind.NOT_READY, "draining: the server is shutting down" if self.draining
                               else "not ready: the models are loading", retry_after_s=1)
        with contextlib.ExitStack() as stack:
            stack.enter_context(self.engine.runner(params.model.name).admit(reserved))
            if obj is not None:
                stack.enter_context(self.engine.runner(obj.detector.name).admit(reserved))
            yield

    # --- plain requests ---
    def _prepare(self, data: bytes, params: Params) -> _Prepared:
        t0 = time.monotonic()
        frame = decode_image(data, self.settings.max_pixels)
        net, framing = frame_to_input(frame, params.model.input_size, params.scale)
        return _Prepared(frame, net, framing, time.monotonic() - t0)

    @staticmethod
    def _rank(params: Params, framing: Framing, rects: np.ndarray, scores: np.ndarray,
              stats: RunStats) -> _RankedInFrame:
        """Runs in the engine's worker: NMS in network pixels, then back to frame pixels."""
        t0 = time.monotonic()
        ranked = rank_grasps(rects, scores, top_k=params.top_k, min_score=params.min_score)
        return _RankedInFrame(framing.to_frame(ranked.rects), ranked.scores, stats, time.monotonic() - t0)

    def _ranker(self, params: Params, framing: Framing) -> Callable[..., _RankedInFrame | Future]:
        """The engine's ``finish`` callback: rank in the worker, or hand the rows to the decode pool."""
        rank = partial(self._rank, params, framing)
        if not self._rank_in_pool:
            return rank
        return lambda rects, scores, stats: self._pool.submit(rank, rects, scores, stats)

    async def _ranked(self, future: Future) -> _RankedInFrame:
        """The ranked grasps of a job submitted with :meth:`_ranker`."""
        result = await asyncio.wrap_future(future)
        return await asyncio.wrap_future(result) if self._rank_in_pool else result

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
        future = runner.submit(prep.net, deadline, self._ranker(params, prep.framing))
        try:
            async with asyncio.timeout(deadline - time.monotonic()):
                ranked = await self._ranked(future)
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
            obj = self.object_request(self.object_classes[0], None)
            assert obj is not None
            await self.detect_object(data, params, obj, self.deadline(started, None), started)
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

    def _prepare_object(self, data: bytes, params: Params, det: ModelInfo) -> tuple[_Prepared, np.ndarray, Letterbox]:
        """The grasp net's input and the detector's: at the same metres per pixel when the detector states its
        object scale (the request's ``scale`` carried over, :meth:`DetectorInfo.frame_scale`), else letterboxed."""
        prep = self._prepare(data, params)
        t0 = time.monotonic()
        assert det.detector is not None
        scale = det.detector.frame_scale(params.scale, params.model.object_scale)
        img, lb = detector_image(prep.frame, det.input_size, scale)
        return _Prepared(prep.frame, prep.net, prep.framing, prep.seconds + time.monotonic() - t0), img, lb

    @staticmethod
    def _decode(info: ModelInfo, lb: Letterbox, *row: Any) -> _Decoded:
        """Runs in the detector's worker: decoding + class-aware NMS, boxes back to frame pixels."""
        *outs, stats = row
        t0 = time.monotonic()
        assert info.detector is not None
        names = info.output_names
        boxes = decode_outputs({n: o[None] for n, o in zip(names, outs, strict=True)},
                               info.detector).mapped(lb)  # each class at its own threshold
        return _Decoded(boxes, stats, time.monotonic() - t0)

    async def detect_object(self, data: bytes, params: Params, obj: ObjectRequest, deadline: float,
                            started: float) -> ObjectDetection:
        """Grasps and objects of one image (both networks queued at once), then the grasps on the object
        (call inside :meth:`admit` with ``obj``; ``obj`` comes from :meth:`object_request`)."""
        det_info = obj.detector
        self._check(deadline, "decoding")
        prep, img, lb = await self.run_in_pool(self._prepare_object, data, params, det_info)
        self._check(deadline, "inference")
        # rank many candidates: the grasps on the object need not be among the frame's top_k
        wide = Params(params.model, self.settings.max_top_k, params.min_score, params.scale)
        g_future = self.engine.runner(params.model.name).submit(prep.net, deadline,
                                                               self._ranker(wide, prep.framing))
        d_future = self.engine.runner(det_info.name).submit(img, deadline, partial(self._decode, det_info, lb))
        try:
            async with asyncio.timeout(deadline - time.monotonic()):
                ranked, decoded = await asyncio.gather(self._ranked(g_future), asyncio.wrap_future(d_future))
        except TimeoutError:
            raise ServiceError(ErrorKind.DEADLINE_EXCEEDED, "deadline passed during inference") from None
        t0 = time.monotonic()
        query = select_object_grasps(decoded.boxes, ranked.rects, ranked.scores, obj.name, obj.rule)
        select_s = time.monotonic() - t0
        gname = params.model.name
        self.metrics.stage_seconds.labels("decode", gname).observe(prep.seconds)
        self.metrics.stage_seconds.labels("postprocess", gname).observe(ranked.seconds)
        self.metrics.stage_seconds.labels("postprocess", det_info.name).observe(decoded.seconds + select_s)
        self.metrics.object_requests.labels(obj.name, str(query.found).lower()).inc()
        timing = Timing(decode=prep.seconds * MS, queue=max(ranked.stats.queue_s, decoded.stats.queue_s) * MS,
                        inference=max(ranked.stats.inference_s, decoded.stats.inference_s) * MS,
                        postprocess=(ranked.seconds + decoded.seconds + select_s) * MS,
                        total=(time.monotonic() - started) * MS)
        h, w = prep.frame.shape[:2]
        grasps = Detection(params.model, w, h, ranked.rects, ranked.scores, timing, prep.frame)
        detect_ms = (decoded.stats.queue_s + decoded.stats.inference_s + decoded.seconds) * MS
        return ObjectDetection(grasps, det_info, query.limited(params.top_k), detect_ms)

    # --- the process around requests ---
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
