"""The HTTP API (FastAPI): grasps, rendered grasps, the page, Open Inference Protocol health and metadata.

Routes: ``POST /grasps`` (``?object=NAME``: only grasps on that detected object), ``GET /objects``,
``POST /grasps/render``, ``GET /``, ``GET /v2``,
``GET /v2/health/live``, ``GET /v2/health/ready``, ``GET /v2/models/{name}``,
``GET /v2/models/{name}/ready``, ``GET /metrics``; OpenAPI docs at ``/docs``.
Errors are JSON ``{"error": {"code", "message"}}`` with the status from
``service.errors.ERROR_TABLE``.  With access tokens configured, ``/grasps*`` need
``Authorization: Bearer <token>`` (``service.security.check_token``, else 401); health,
metadata and ``/metrics`` stay open for probes and Prometheus.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Annotated, Any

from fastapi import Depends, FastAPI, Header, Query, Request, Security
from fastapi.exceptions import RequestValidationError
from fastapi.responses import HTMLResponse, JSONResponse, Response
from fastapi.security import HTTPBearer
from prometheus_client import CONTENT_TYPE_LATEST, generate_latest
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.formparsers import MultiPartException
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from grasp import __version__
from grasp.objects import RULES
from service.detector import Detection, Detector, ObjectDetection
from service.engine import ModelInfo
from service.errors import ErrorKind, ServiceError
from service.images import check_media_type, media_type
from service.metrics import Metrics
from service.render import render_png
from service.security import AUTHORIZATION, Tokens, check_token

MULTIPART = "multipart/form-data"
IMAGE_FIELD = "image"
MAX_FORM_FIELDS = 8
UNMATCHED_ROUTE = "unmatched"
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


def create_app(detector: Detector, metrics: Metrics, tokens: Tokens | None = None) -> FastAPI:
    """The FastAPI app over a started (or starting) detector; ``tokens``: ``/grasps*`` need one."""
    settings = detector.settings
    app = FastAPI(title="Grasp detection service", version=__version__,
                  description="Parallel-jaw grasp detection over ONNX models (Bergamini et al. 2020).")
    app.add_middleware(_MetricsMiddleware, metrics=metrics)
    page = PAGE.read_text(encoding="utf-8")

    @app.exception_handler(ServiceError)
    async def _service_error(_: Request, err: ServiceError) -> JSONResponse:
        metrics.rejections.labels(err.kind.value).inc()
        return _error_response(err)

    @app.exception_handler(RequestValidationError)
    async def _validation_error(_: Request, err: RequestValidationError) -> JSONResponse:
        problems = "; ".join(f"{'.'.join(map(str, e['loc']))}: {e['msg']}" for e in err.errors())
        return await _service_error(_, ServiceError(ErrorKind.INVALID_ARGUMENT, problems))

    # Declared for the OpenAPI page (its Authorize button); the check reads the raw header itself.
    bearer = HTTPBearer(auto_error=False, description="an access token (when the service has tokens on)")

    async def require_token(request: Request, _: Annotated[object, Security(bearer)] = None) -> None:
        check_token(tokens, request.headers.getlist(AUTHORIZATION))

    guarded = [Depends(require_token)] if tokens is not None else []

    async def detect(request: Request, model: str | None, top_k: int | None, min_score: float | None,
                     scale: float | None, deadline_ms: float | None) -> Detection:
        started = time.monotonic()
        params = detector.params(model, top_k, min_score, scale)
        deadline = detector.deadline(started, deadline_ms)
        with detector.admit(params):
            data = await read_image(request, settings.max_body_bytes)
            return await detector.detect(data, params, deadline, started)

    async def detect_object(request: Request, model: str | None, top_k: int | None, min_score: float | None,
                            scale: float | None, deadline_ms: float | None, name: str,
                            rule: str | None) -> ObjectDetection:
        started = time.monotonic()
        params = detector.params(model, top_k, min_score, scale)
        det_info, rule = detector.object_request(name, rule)
        deadline = detector.deadline(started, deadline_ms)
        with detector.admit_object(params, det_info):
            data = await read_image(request, settings.max_body_bytes)
            return await detector.detect_object(data, params, name, rule, deadline, started)

    @app.post("/grasps", openapi_extra={"requestBody": IMAGE_BODY}, dependencies=guarded,
              summary="Ranked grasps of one image, in its pixels (optionally only on a named object)")
    async def grasps(request: Request, model: ModelQ = None, top_k: TopKQ = None, min_score: MinScoreQ = None,
                     scale: ScaleQ = None, deadline_ms: DeadlineH = None, object: ObjectQ = None,  # noqa: A002
                     rule: RuleQ = None) -> dict:
        if object is not None:
            return (await detect_object(request, model, top_k, min_score, scale, deadline_ms, object,
                                        rule)).to_json()
        if rule is not None:
            raise ServiceError(ErrorKind.INVALID_ARGUMENT, "rule applies to object requests (?object=NAME)")
        return (await detect(request, model, top_k, min_score, scale, deadline_ms)).to_json()

    @app.get("/objects", summary="Object classes the loaded detector finds (for ?object=)")
    async def objects() -> dict:
        det = detector.object_detector
        return {"detector": det.alias if det else None, "detector_version": det.version if det else None,
                "classes": list(detector.object_classes), "rules": list(RULES)}

    @app.post("/grasps/render", openapi_extra={"requestBody": IMAGE_BODY}, response_class=Response,
              dependencies=guarded,
              responses={200: {"content": {"image/png": {}}}},
              summary="The image with its grasps drawn (PNG)")
    async def grasps_render(request: Request, model: ModelQ = None, top_k: TopKQ = None,
                            min_score: MinScoreQ = None, scale: ScaleQ = None,
                            deadline_ms: DeadlineH = None) -> Response:
        det = await detect(request, model, top_k, min_score, scale, deadline_ms)
        png = await detector.run_in_pool(render_png, det.frame, det.rects)
        return Response(png, media_type="image/png")

    @app.get("/", response_class=HTMLResponse, include_in_schema=False)
    async def index() -> HTMLResponse:
        return HTMLResponse(page)

    @app.get("/v2", summary="Server metadata")
    async def server_metadata() -> dict:
        return {"name": "grasp-service", "version": __version__, "extensions": [],
                "models": sorted(detector.engine.models)}

    @app.get("/v2/health/live", summary="Live: the process answers")
    async def live() -> dict:
        return {"live": True}

    @app.get("/v2/health/ready", summary="Ready: models loaded and warm, not draining (503 otherwise)")
    async def ready() -> JSONResponse:
        return JSONResponse({"ready": detector.ready}, status_code=200 if detector.ready else 503)

    @app.get("/v2/models/{name}", summary="Model metadata (name or alias)")
    async def model_meta(name: str) -> dict:
        info = _model(name)
        return model_metadata(info, detector.engine.runner(info.name).execution)

    @app.get("/v2/models/{name}/ready", summary="Model ready (503 otherwise)")
    async def model_ready(name: str) -> JSONResponse:
        info = _model(name)
        return JSONResponse({"name": info.name, "ready": detector.ready},
                            status_code=200 if detector.ready else 503)

    @app.get("/metrics", include_in_schema=False)
    async def prometheus() -> Response:
        return Response(generate_latest(metrics.registry), media_type=CONTENT_TYPE_LATEST)

    def _model(name: str) -> ModelInfo:
        try:
            return detector.engine.runner(name).info
        except ServiceError:
            raise ServiceError(ErrorKind.NOT_FOUND, f"no model {name!r}; loaded: "
                               f"{sorted(detector.engine.models)}") from None

    return app
