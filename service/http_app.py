"""The HTTP API (FastAPI): grasps, rendered grasps, the page, Open Inference Protocol health and metadata.

Routes: ``POST /grasps`` (``?object=NAME``: only grasps on that detected object), ``GET /objects``,
``POST /grasps/render``, ``GET /``, ``GET /v2``,
``GET /v2/health/live``, ``GET /v2/health/ready``, ``GET /v2/models/{name}``,
``GET /v2/models/{name}/ready``, ``GET /metrics``; OpenAPI docs at ``/docs``.
Errors are JSON ``{"error": {"code", "message"}}`` with the status from
``service.errors.ERROR_TABLE``.  With access tokens configured, ``/grasps*`` need
``Authorization: Bearer <token>`` (``service.security.check_token``, else 401); health,
metadata and ``/metrics`` stay open for probes and Prometheus.

The routes are module-level functions on two routers (``detection_routes``, token-guarded, and
``open_routes``); each takes the request pipeline (``service.pipeline``) from ``app.state``, where
:func:`create_app` puts it with the metrics and tokens.
"""

from __future__ import annotations

import collections
import time
from functools import partial
from pathlib import Path
from typing import Annotated, Any

from fastapi import APIRouter, Depends, FastAPI, Header, Query, Request, Security
from fastapi.exceptions import RequestValidationError
from fastapi.responses import HTMLResponse, JSONResponse, Response
from fastapi.security import HTTPBearer
from prometheus_client import CONTENT_TYPE_LATEST, generate_latest
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.formparsers import MultiPartException
from starlette.requests import ClientDisconnect
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from grasp import __version__
from grasp.objects import RULES
from service.engine import ModelInfo
from service.errors import ErrorKind, ServiceError
from service.images import check_media_type, media_type
from service.metrics import Metrics
from service.pipeline import GraspRequest, RequestPipeline
from service.render import render_png
from service.results import Detection, ObjectDetection
from service.security import AUTHORIZATION, Tokens, check_token

MULTIPART = "multipart/form-data"
IMAGE_FIELD = "image"
MAX_FORM_FIELDS = 8
UNMATCHED_ROUTE = "unmatched"
BODY_NOT_RECEIVED = "body_not_received"  # the route label of a request whose client left before its body arrived
CLIENT_CLOSED_REQUEST = 499  # nginx's status for a client gone before its answer (a metrics label only)
PLATFORM = "onnxruntime_onnx"
PAGE = Path(__file__).resolve().parent / "static" / "index.html"
_BINARY = {"type": "string", "format": "binary"}
IMAGE_BODY = {"content": {
    "image/jpeg": {"schema": _BINARY},
    "image/png": {"schema": _BINARY},
    MULTIPART: {"schema": {"type": "object", "properties": {IMAGE_FIELD: _BINARY},
                           "required": [IMAGE_FIELD]}},
}, "required": True}

ModelQ = Annotated[str | None, Query(description='"multi" (default) or "single"')]
TopKQ = Annotated[int | None, Query(description="how many ranked grasps (default 5)")]
MinScoreQ = Annotated[float | None, Query(description="drop grasps scoring below this, in [0, 1]")]
ScaleQ = Annotated[float | None, Query(
    description="network px per image px; default the model's object scale (0.7 for 640x480 camera "
                "frames); 1 for Cornell crops")]
ObjectQ = Annotated[str | None, Query(
    description="only grasps on detected instances of this object class (GET /objects lists them); "
                'absent -> 200 with "found": false and no grasps')]
RuleQ = Annotated[str | None, Query(
    description=f"grasp chosen on each instance: {' or '.join(RULES)} (default highest_score)")]
DeadlineH = Annotated[float | None, Header(alias="X-Deadline-Ms",
                                           description="answer within this many ms or get 504")]


def _error_response(err: ServiceError) -> JSONResponse:
    return JSONResponse(err.to_json(), status_code=err.http_status, headers=err.http_headers())


class _MetricsMiddleware:
    """Request latency by route template and status; counts every error response as a rejection."""

    def __init__(self, app: ASGIApp, metrics: Metrics) -> None:
        self.app = app
        self.metrics = metrics

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        started = time.monotonic()
        status = {"code": 500}

        async def send_wrapper(message: Message) -> None:
            if message["type"] == "http.response.start":
                status["code"] = message["status"]
            await send(message)

        try:
            await self.app(scope, receive, send_wrapper)
        finally:
            route = scope.get("route")
            self.metrics.request_seconds.labels(
                "http", getattr(route, "path", UNMATCHED_ROUTE), str(status["code"])
            ).observe(time.monotonic() - started)


class _BodyFirst:
    """A request reaches the app only once its whole body has arrived (bodies declared over ``limit`` bytes, or
    growing past it, go on as they come, for the app to refuse: 413).

    A client that leaves, or is closed for missing its receipt deadline (``service.connections``), before its
    body has arrived then costs this one awaited message instead of a request unwound through the routes; a
    wave of 1,500 slow bodies shed at once cost the event loop up to a second that way (docs/SERVICE.md, the
    soak). It is counted under the route ``body_not_received`` with nginx's 499.
    """

    def __init__(self, app: ASGIApp, metrics: Metrics, limit: int) -> None:
        self.app, self.metrics, self.limit = app, metrics, limit

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        declared = dict(scope.get("headers") or ()).get(b"content-length", b"")
        if scope["type"] != "http" or (declared.isdigit() and int(declared) > self.limit):
            await self.app(scope, receive, send)
            return
        started = time.monotonic()
        held: collections.deque[Message] = collections.deque()
        size = 0
        while not held or (held[-1].get("more_body", False) and size <= self.limit):
            message = await receive()
            if message["type"] == "http.disconnect":
                self.metrics.request_seconds.labels("http", BODY_NOT_RECEIVED, str(CLIENT_CLOSED_REQUEST)).observe(
                    time.monotonic() - started)
                return
            held.append(message)
            size += len(message.get("body", b""))

        async def replay() -> Message:
            return held.popleft() if held else await receive()

        await self.app(scope, replay, send)


async def _read_body(request: Request, limit: int) -> bytes:
    """The request body, refusing (413) past ``limit`` bytes: by Content-Length, then while streaming."""
    declared = request.headers.get("content-length")
    if declared is not None and declared.isdigit() and int(declared) > limit:
        raise ServiceError(ErrorKind.BODY_TOO_LARGE, f"body of {declared} bytes is over the limit of {limit}")
    chunks, size = [], 0
    async for chunk in request.stream():
        size += len(chunk)
        if size > limit:
            raise ServiceError(ErrorKind.BODY_TOO_LARGE, f"body is over the limit of {limit} bytes")
        chunks.append(chunk)
    return b"".join(chunks)


async def read_image(request: Request, limit: int) -> bytes:
    """Image bytes from a raw JPEG/PNG body or from the multipart field ``image``."""
    mt = media_type(request.headers.get("content-type"))
    if mt != MULTIPART:
        check_media_type(mt)
        return await _read_body(request, limit)
    body = await _read_body(request, limit)

    async def replay() -> Message:
        return {"type": "http.request", "body": body, "more_body": False}

    try:
        form = await Request(request.scope, replay).form(max_files=1, max_fields=MAX_FORM_FIELDS)
    except (MultiPartException, StarletteHTTPException) as e:
        raise ServiceError(ErrorKind.BAD_IMAGE, f"malformed multipart body: {e}") from None
    try:
        upload = form.get(IMAGE_FIELD)
        if upload is None or isinstance(upload, str):
            raise ServiceError(ErrorKind.BAD_IMAGE, f"multipart body has no file field {IMAGE_FIELD!r}")
        check_media_type(upload.content_type, allow_sniffing=True)
        return await upload.read()
    finally:
        await form.close()


def model_metadata(info: ModelInfo, execution: dict[str, Any]) -> dict[str, Any]:
    """Open Inference Protocol model metadata, and where the model runs (``execution``: provider, device,
    precision, I/O binding, onnxruntime's providers)."""
    return {
        "name": info.name,
        "versions": [info.version],
        "platform": PLATFORM,
        "inputs": [vars(s) for s in info.inputs],
        "outputs": [vars(s) for s in info.outputs],
        "parameters": {"alias": info.alias, **info.metadata},
        "execution": execution,
    }




# ---------------------------------------------------------------- app state and dependencies


def get_pipeline(request: Request) -> RequestPipeline:
    """The app's request pipeline (``app.state.pipeline``, set by :func:`create_app`)."""
    return request.app.state.pipeline


Pipeline = Annotated[RequestPipeline, Depends(get_pipeline)]
# Declared for the OpenAPI page (its Authorize button); the check reads the raw header itself.
_BEARER = HTTPBearer(auto_error=False, description="an access token (when the service has tokens on)")


async def require_token(request: Request, _: Annotated[object, Security(_BEARER)] = None) -> None:
    """The ``/grasps*`` guard: ``service.security.check_token`` on the Authorization header."""
    check_token(request.app.state.tokens, request.headers.getlist(AUTHORIZATION))


async def _service_error(request: Request, err: ServiceError) -> JSONResponse:
    request.app.state.metrics.rejections.labels(err.kind.value).inc()
    return _error_response(err)


async def _client_gone(request: Request, err: ClientDisconnect) -> Response:
    """The client closed (or was closed for missing its deadline, ``service.connections``) before its body
    arrived: nobody is left to answer, and the metrics show nginx's 499."""
    return Response(status_code=CLIENT_CLOSED_REQUEST)


async def _validation_error(request: Request, err: RequestValidationError) -> JSONResponse:
    problems = "; ".join(f"{'.'.join(map(str, e['loc']))}: {e['msg']}" for e in err.errors())
    return await _service_error(request, ServiceError(ErrorKind.INVALID_ARGUMENT, problems))


async def _serve(request: Request, pipeline: RequestPipeline, ask: GraspRequest) -> Detection | ObjectDetection:
    """One request through the pipeline, the image read from the body."""
    started = time.monotonic()
    return await pipeline.handle(ask, partial(read_image, request, pipeline.settings.max_body_bytes), started)


def _model(pipeline: RequestPipeline, name: str) -> ModelInfo:
    try:
        return pipeline.engine.runner(name).info
    except ServiceError:
        raise ServiceError(ErrorKind.NOT_FOUND, f"no model {name!r}; loaded: "
                           f"{sorted(pipeline.engine.models)}") from None


# ---------------------------------------------------------------- detection routes (token-guarded)

detection_routes = APIRouter()


@detection_routes.post("/grasps", openapi_extra={"requestBody": IMAGE_BODY},
                       summary="Ranked grasps of one image, in its pixels (optionally only on a named object)")
async def grasps(request: Request, pipeline: Pipeline, model: ModelQ = None, top_k: TopKQ = None,
                 min_score: MinScoreQ = None, scale: ScaleQ = None, deadline_ms: DeadlineH = None,
                 object: ObjectQ = None, rule: RuleQ = None) -> dict:  # noqa: A002
    ask = GraspRequest(model, top_k, min_score, scale, deadline_ms, object, rule)
    return (await _serve(request, pipeline, ask)).to_json()


@detection_routes.post("/grasps/render", openapi_extra={"requestBody": IMAGE_BODY}, response_class=Response,
                       responses={200: {"content": {"image/png": {}}}},
                       summary="The image with its grasps drawn (PNG)")
async def grasps_render(request: Request, pipeline: Pipeline, model: ModelQ = None, top_k: TopKQ = None,
                        min_score: MinScoreQ = None, scale: ScaleQ = None,
                        deadline_ms: DeadlineH = None) -> Response:
    det = await _serve(request, pipeline, GraspRequest(model, top_k, min_score, scale, deadline_ms))
    assert isinstance(det, Detection)  # no object was asked for
    png = await pipeline.run_in_pool(render_png, det.frame, det.rects)
    return Response(png, media_type="image/png")


# ---------------------------------------------------------------- open routes: page, objects, health, metadata

open_routes = APIRouter()


@open_routes.get("/objects", summary="Object classes the loaded detector finds (for ?object=)")
async def objects(pipeline: Pipeline) -> dict:
    det = pipeline.object_detector
    info = det.detector if det else None
    return {"detector": det.alias if det else None, "detector_version": det.version if det else None,
            "classes": list(pipeline.object_classes), "rules": list(RULES),
            "conf_threshold": info.conf if info else None, "object_scale": info.object_scale if info else None,
            "conf_thresholds": {c: info.conf_of(c) for c in info.classes} if info else None}


@open_routes.get("/", response_class=HTMLResponse, include_in_schema=False)
async def index(request: Request) -> HTMLResponse:
    return HTMLResponse(request.app.state.page)


@open_routes.get("/v2", summary="Server metadata")
async def server_metadata(pipeline: Pipeline) -> dict:
    return {"name": "grasp-service", "version": __version__, "extensions": [],
            "models": sorted(pipeline.engine.models)}


@open_routes.get("/v2/health/live", summary="Live: the process answers")
async def live() -> dict:
    return {"live": True}


@open_routes.get("/v2/health/ready", summary="Ready: models loaded and warm, not draining (503 otherwise)")
async def ready(pipeline: Pipeline) -> JSONResponse:
    return JSONResponse({"ready": pipeline.ready}, status_code=200 if pipeline.ready else 503)


@open_routes.get("/v2/models/{name}", summary="Model metadata (name or alias)")
async def model_meta(pipeline: Pipeline, name: str) -> dict:
    info = _model(pipeline, name)
    return model_metadata(info, pipeline.engine.runner(info.name).execution)


@open_routes.get("/v2/models/{name}/ready", summary="Model ready (503 otherwise)")
async def model_ready(pipeline: Pipeline, name: str) -> JSONResponse:
    info = _model(pipeline, name)
    return JSONResponse({"name": info.name, "ready": pipeline.ready},
                        status_code=200 if pipeline.ready else 503)


@open_routes.get("/metrics", include_in_schema=False)
async def prometheus(request: Request) -> Response:
    return Response(generate_latest(request.app.state.metrics.registry), media_type=CONTENT_TYPE_LATEST)


# ---------------------------------------------------------------- the app


def create_app(pipeline: RequestPipeline, metrics: Metrics, tokens: Tokens | None = None) -> FastAPI:
    """The FastAPI app over a started (or starting) pipeline; ``tokens``: ``/grasps*`` need one."""
    app = FastAPI(title="Grasp detection service", version=__version__,
                  description="Parallel-jaw grasp detection over ONNX models (Bergamini et al. 2020).")
    app.state.pipeline = pipeline
    app.state.metrics = metrics
    app.state.tokens = tokens
    app.state.page = PAGE.read_text(encoding="utf-8")
    app.add_middleware(_MetricsMiddleware, metrics=metrics)
    app.add_middleware(_BodyFirst, metrics=metrics, limit=pipeline.settings.max_body_bytes)  # outermost
    app.add_exception_handler(ServiceError, _service_error)
    app.add_exception_handler(RequestValidationError, _validation_error)
    app.add_exception_handler(ClientDisconnect, _client_gone)
    app.include_router(detection_routes, dependencies=[Depends(require_token)] if tokens is not None else [])
    app.include_router(open_routes)
    return app
