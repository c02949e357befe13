"""The gRPC API (``grasp.v1.GraspDetector``) over the shared request pipeline, with health and reflection.

Each frame goes through ``service.pipeline.RequestPipeline.handle`` (as HTTP requests do); replies
are built from its result (``to_result``).

* ``Detect``: one frame, its result; errors are statuses from ``service.errors.ERROR_TABLE``.
* ``Frame.object`` (optionally with ``Frame.rule``, as HTTP's ``?object=&rule=``): the grasps on that
  detected object only; a bad rule, or a rule without an object, is INVALID_ARGUMENT.
* ``DetectStream``: one result per processed frame, same ``frame_id``; a client that reads no result
  for ``grpc_stream_write_timeout_s`` is ended with DEADLINE_EXCEEDED.  A stream
  holds at most one frame in work and one pending; a newer frame replaces the
  pending one, which is dropped and counted (``dropped_before``), so a client
  sending faster than it is served sees fresh results, never a growing queue.
  Its frames are admitted past the models' capacity (``service.engine``): a flood of
  ``Detect`` or HTTP requests gets QUEUE_FULL, the stream keeps its frames.
  A frame that cannot be served gets a result with ``error`` set.
* ``grpc.health.v1.Health`` answers from the pipeline's readiness (NOT_SERVING
  while loading or draining); server reflection lists all three services.
* Keepalive settings let clients ping every 10 s or more without GOAWAY.
* Security (``service.security``): TLS from the settings' certificate (mutual TLS with
  ``grpc_client_ca_file``); with access tokens, every call but health needs ``authorization:
  Bearer <token>`` metadata, else UNAUTHENTICATED.
"""

from __future__ import annotations

import asyncio
import contextlib
import time
from collections.abc import AsyncIterator
from functools import partial

import grpc
import numpy as np
from grpc_health.v1 import health, health_pb2, health_pb2_grpc
from grpc_reflection.v1alpha import reflection

from grasp.geometry import to_corners
from grasp_rpc.v1 import grasp_pb2, grasp_pb2_grpc
from service.errors import RETRYABLE, ErrorKind, ServiceError
from service.metrics import GRPC_STALLED_READER, Metrics
from service.pipeline import GraspRequest, RequestPipeline
from service.results import Detection, ObjectDetection
from service.security import ServerTls, TokenInterceptor, Tokens
from service.settings import Settings

SERVICE_NAME = grasp_pb2.DESCRIPTOR.services_by_name["GraspDetector"].full_name
DETECT_ROUTE = f"/{SERVICE_NAME}/Detect"
STREAM_ROUTE = f"/{SERVICE_NAME}/DetectStream"
MS = 1000.0
FRAME_OVERHEAD_BYTES = 64 * 1024  # Frame fields besides the image
HEALTH_POLL_S = 0.25  # how often Health.Watch looks at readiness
MIN_RECV_PING_INTERVAL_ARG = "grpc.http2.min_ping_interval_without_data_ms"


def server_options(settings: Settings) -> list[tuple[str, int]]:
    """Channel arguments: keepalive tolerant of 10-30 s client pings, message size from the body limit."""
    return [
        ("grpc.keepalive_time_ms", settings.grpc_keepalive_time_ms),
        ("grpc.keepalive_timeout_ms", settings.grpc_keepalive_timeout_ms),
        ("grpc.keepalive_permit_without_calls", 1),
        # The server-side ("recv") limit; the C name GRPC_ARG_HTTP2_MIN_RECV_PING_INTERVAL_WITHOUT_DATA_MS
        # is this string (grpc.http2.min_recv_ping_interval_without_data_ms is silently ignored).
        (MIN_RECV_PING_INTERVAL_ARG, settings.grpc_min_ping_interval_ms),
        ("grpc.http2.max_pings_without_data", 0),
        ("grpc.max_receive_message_length", settings.max_body_bytes + FRAME_OVERHEAD_BYTES),
        # Slow and idle clients (docs/SERVICE.md "Slow and idle clients"): a connection must finish its
        # handshake (TLS, the HTTP/2 preface and SETTINGS) within the header deadline, one without calls
        # gets GOAWAY after the idle time, and connections past the budget are closed at accept.
        ("grpc.server_handshake_timeout_ms", int(settings.header_timeout_s * MS)),
        ("grpc.max_connection_idle_ms", settings.grpc_max_connection_idle_ms),
        ("grpc.max_allowed_incoming_connections", settings.grpc_max_connections),
    ]


def grasp_protos(rects: np.ndarray, scores: np.ndarray) -> list[grasp_pb2.Grasp]:
    """Ranked rects (K, 5) and scores (K,) as protobuf grasps (the JSON records' fields,
    ``grasp.postprocess.grasps_to_json``)."""
    return [
        grasp_pb2.Grasp(center=grasp_pb2.Point(x=float(r[0]), y=float(r[1])), width=float(r[2]),
                        height=float(r[3]), angle=float(r[4]), score=float(s),
                        corners=[grasp_pb2.Point(x=float(x), y=float(y)) for x, y in c])
        for r, s, c in zip(rects, scores, to_corners(rects), strict=True)
    ]


def _result(det: Detection, frame: grasp_pb2.Frame, grasps: list[grasp_pb2.Grasp],
            found: bool) -> grasp_pb2.GraspResult:
    t = det.timing
    return grasp_pb2.GraspResult(
        frame_id=frame.frame_id, capture_time_ns=frame.capture_time_ns, model=det.model.alias,
        model_version=det.model.version, width=det.width, height=det.height, grasps=grasps,
        timing=grasp_pb2.Timing(decode_ms=t.decode, queue_ms=t.queue, inference_ms=t.inference,
                                postprocess_ms=t.postprocess, total_ms=t.total),
        found=found)


def to_proto(det: Detection, frame: grasp_pb2.Frame) -> grasp_pb2.GraspResult:
    """A detection as the result of ``frame``."""
    return _result(det, frame, grasp_protos(det.rects, det.scores), found=True)


def to_object_proto(obj: ObjectDetection, frame: grasp_pb2.Frame) -> grasp_pb2.GraspResult:
    """An object request's result: the grasps on the instances (instances by detection confidence, each
    one's grasps in rule order), ``found`` and the instances as ``objects``."""
    q = obj.query
    result = _result(obj.grasps, frame, grasp_protos(q.rects, q.scores), found=q.found)
    result.rule = q.rule
    result.objects.extend(grasp_pb2.DetectedObject(label=g.instance.cls, score=float(g.instance.score),
                                                   box=[float(v) for v in g.instance.box])
                          for g in q.instances)
    return result


def to_result(result: Detection | ObjectDetection, frame: grasp_pb2.Frame) -> grasp_pb2.GraspResult:
    """The pipeline's result for ``frame`` as its reply."""
    return to_object_proto(result, frame) if isinstance(result, ObjectDetection) else to_proto(result, frame)


class _LatestFrame:
    """A stream's pending slot: holds the newest unserved frame; replacing one counts a drop."""

    def __init__(self, metrics: Metrics) -> None:
        self._item: tuple[grasp_pb2.Frame, float] | None = None
        self._closed = False
        self._event = asyncio.Event()
        self._metrics = metrics
        self.dropped = 0

    def put(self, frame: grasp_pb2.Frame) -> None:
        if self._item is not None:
            self.dropped += 1
            self._metrics.stream_frames.labels("dropped").inc()
        self._item = (frame, time.monotonic())
        self._event.set()

    def close(self) -> None:
        self._closed = True
        self._event.set()

    async def take(self) -> tuple[grasp_pb2.Frame, float] | None:
        """The newest frame and when it arrived; None once the client has finished sending."""
        while True:
            if self._item is not None:
                item, self._item = self._item, None
                return item
            if self._closed:
                return None
            self._event.clear()
            await self._event.wait()


class GraspDetectorServicer(grasp_pb2_grpc.GraspDetectorServicer):
    """Detect and DetectStream over the shared :class:`RequestPipeline`."""

    def __init__(self, pipeline: RequestPipeline, metrics: Metrics) -> None:
        self.pipeline = pipeline
        self.metrics = metrics

    async def _detect(self, frame: grasp_pb2.Frame, started: float, context: grpc.aio.ServicerContext,
                      stream: bool = False) -> grasp_pb2.GraspResult:
        remaining = context.time_remaining()
        ask = GraspRequest(model=frame.model or None, top_k=frame.top_k or None, min_score=frame.min_score,
                           scale=frame.scale or None, deadline_ms=None if remaining is None else remaining * MS,
                           object=frame.object or None, rule=frame.rule or None, stream=stream)
        return to_result(await self.pipeline.handle(ask, partial(self._image, frame), started), frame)

    async def _image(self, frame: grasp_pb2.Frame) -> bytes:
        """The frame's image, refused (BODY_TOO_LARGE) over the body limit."""
        limit = self.pipeline.settings.max_body_bytes
        if len(frame.image) > limit:
            raise ServiceError(ErrorKind.BODY_TOO_LARGE, f"image of {len(frame.image)} bytes is over the "
                               f"limit of {limit}")
        return frame.image

    def _observe(self, route: str, code: grpc.StatusCode, started: float) -> None:
        self.metrics.request_seconds.labels("grpc", route, code.name).observe(time.monotonic() - started)

    async def Detect(self, request: grasp_pb2.Frame,  # noqa: N802 (gRPC method name)
                     context: grpc.aio.ServicerContext) -> grasp_pb2.GraspResult:
        started = time.monotonic()
        try:
            result = await self._detect(request, started, context)
        except ServiceError as err:
            self.metrics.rejections.labels(err.kind.value).inc()
            self._observe(DETECT_ROUTE, err.grpc_code, started)
            metadata = (("retry-after", str(err.retry_after_s)),) if err.kind in RETRYABLE else ()
            await context.abort(err.grpc_code, err.message, trailing_metadata=metadata)
        self._observe(DETECT_ROUTE, grpc.StatusCode.OK, started)
        return result

    async def _read(self, requests: AsyncIterator[grasp_pb2.Frame], slot: _LatestFrame) -> None:
        try:
            async for frame in requests:
                self.metrics.stream_frames.labels("received").inc()
                slot.put(frame)
        finally:
            slot.close()

    async def DetectStream(self, request_iterator: AsyncIterator[grasp_pb2.Frame],  # noqa: N802
                           context: grpc.aio.ServicerContext) -> None:
        slot = _LatestFrame(self.metrics)
        write_timeout_s = self.pipeline.settings.grpc_stream_write_timeout_s
        reader = asyncio.create_task(self._read(request_iterator, slot))
        try:
            while (item := await slot.take()) is not None:
                frame, received = item
                if self.pipeline.draining:
                    await context.abort(grpc.StatusCode.UNAVAILABLE, "draining: the server is shutting down")
                try:
                    result = await self._detect(frame, received, context, stream=True)
                    self._observe(STREAM_ROUTE, grpc.StatusCode.OK, received)
                except ServiceError as err:
                    self.metrics.rejections.labels(err.kind.value).inc()
                    self._observe(STREAM_ROUTE, err.grpc_code, received)
                    result = grasp_pb2.GraspResult(
                        frame_id=frame.frame_id, capture_time_ns=frame.capture_time_ns,
                        error=grasp_pb2.FrameError(code=err.kind.value, message=err.message))
                result.dropped_before = slot.dropped
                self.metrics.stream_frames.labels("processed").inc()
                try:  # a client that stops reading fills the flow-control window and the write waits
                    await asyncio.wait_for(context.write(result), write_timeout_s)
                except TimeoutError:
                    self.metrics.connections_closed.labels("grpc", GRPC_STALLED_READER).inc()
                    err = ServiceError(ErrorKind.REQUEST_TIMEOUT, f"the client read no result for "
                                       f"{write_timeout_s:g} s: stream ended")
                    await context.abort(err.grpc_code, err.message)
            if reader.done() and not reader.cancelled() and reader.exception() is not None:
                raise reader.exception()
        finally:
            reader.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await reader


class ReadinessHealth(health_pb2_grpc.HealthServicer):
    """``grpc.health.v1``: SERVING exactly when the pipeline is ready (overall and for the API)."""

    def __init__(self, pipeline: RequestPipeline) -> None:
        self.pipeline = pipeline

    def _status(self, service: str) -> int | None:
        if service not in ("", SERVICE_NAME):
            return None
        return (health_pb2.HealthCheckResponse.SERVING if self.pipeline.ready
                else health_pb2.HealthCheckResponse.NOT_SERVING)

    async def Check(self, request: health_pb2.HealthCheckRequest,  # noqa: N802
                    context: grpc.aio.ServicerContext) -> health_pb2.HealthCheckResponse:
        status = self._status(request.service)
        if status is None:
            await context.abort(grpc.StatusCode.NOT_FOUND, f"unknown service {request.service!r}")
        return health_pb2.HealthCheckResponse(status=status)

    async def Watch(self, request: health_pb2.HealthCheckRequest,  # noqa: N802
                    context: grpc.aio.ServicerContext) -> AsyncIterator[health_pb2.HealthCheckResponse]:
        last = None
        while True:
            status = self._status(request.service)
            if status is None:
                status = health_pb2.HealthCheckResponse.SERVICE_UNKNOWN
            if status != last:
                last = status
                yield health_pb2.HealthCheckResponse(status=status)
            await asyncio.sleep(HEALTH_POLL_S)


def create_server(address: str, pipeline: RequestPipeline, metrics: Metrics, tokens: Tokens | None = None,
                  tls: ServerTls | None = None) -> tuple[grpc.aio.Server, int]:
    """An unstarted ``grpc.aio`` server bound to ``address`` (``host:0``: any port) and its port.

    ``tls``: a TLS port (else plaintext); ``tokens``: every call but health needs one.  Call inside
    the event loop that will run it; start with ``await server.start()`` and stop gracefully with
    ``await server.stop(grace_s)``.
    """
    interceptors = [TokenInterceptor(tokens, metrics)] if tokens is not None else []
    server = grpc.aio.server(options=server_options(pipeline.settings), interceptors=interceptors,
                             maximum_concurrent_rpcs=pipeline.settings.grpc_max_concurrent_rpcs)
    grasp_pb2_grpc.add_GraspDetectorServicer_to_server(GraspDetectorServicer(pipeline, metrics), server)
    health_pb2_grpc.add_HealthServicer_to_server(ReadinessHealth(pipeline), server)
    reflection.enable_server_reflection((SERVICE_NAME, health.SERVICE_NAME, reflection.SERVICE_NAME), server)
    port = (server.add_insecure_port(address) if tls is None
            else server.add_secure_port(address, tls.grpc_credentials()))
    if not port:
        raise OSError(f"gRPC could not bind {address}")
    return server, port
