"""The service process: HTTP (uvicorn) and gRPC on one event loop over one engine.

Start-up: bind both listeners (``/v2/health/live`` answers at once), then load
and warm the models off the loop; ready from then on.  Stop (SIGTERM/SIGINT or
:meth:`Service.request_stop`): report not ready, refuse new work (503 /
UNAVAILABLE), let in-flight requests finish within ``shutdown_grace_s``, then
close the listeners and the engine.  TLS and access tokens come from the settings
(``service.security``); they are read and checked here, before anything listens.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import signal
import socket
import sys
import threading
import time
from collections.abc import Callable, Iterator

import cv2
import grpc
import uvicorn

from grasp.onnx_contract import Placement
from service.connections import ConnectionGuard, ReceiptLimits
from service.descriptors import budget_for, raise_file_limit
from service.engine import Engine, EngineConfig, find_models
from service.grpc_server import create_server
from service.http_app import create_app
from service.metrics import Metrics
from service.pipeline import RequestPipeline
from service.security import Tokens, server_tls
from service.settings import Settings

MS = 1000.0
log = logging.getLogger("service")

STOP_SIGNALS = (signal.SIGTERM, signal.SIGINT)
LISTEN_BACKLOG = 1024
HTTP_POLL_S = 0.01
# After draining, time given to keep-alive connections and gRPC calls to close.
LISTENER_CLOSE_S = 1.0


class _Uvicorn(uvicorn.Server):
    """uvicorn without its own signal handlers: the service drains before uvicorn stops."""

    @contextlib.contextmanager
    def capture_signals(self) -> Iterator[None]:
        yield


def engine_config(settings: Settings) -> EngineConfig:
    placement = Placement(settings.provider, settings.device_id, settings.precision, settings.trt_cache_dir)
    return EngineConfig(sessions=settings.sessions, intra_op_threads=settings.intra_op_threads,
                        max_batch=settings.max_batch, max_wait_ms=settings.max_wait_ms,
                        queue_size=settings.queue_size, warmup_runs=settings.warmup_runs,
                        placement=placement, io_binding=settings.io_binding)


def connection_guard(settings: Settings, budget: int, metrics: Metrics) -> ConnectionGuard:
    """The HTTP connections' guard: ``budget`` of them, a share per client address, the receipt deadlines."""
    limits = ReceiptLimits(settings.header_timeout_s, settings.body_timeout_s, settings.body_min_rate_bytes_s)
    peer_cap = max(1, int(budget * settings.peer_connection_share))
    return ConnectionGuard(budget, peer_cap, settings.peer_cap_exempt, limits, metrics)


def event_loop_factory(name: str) -> Callable[[], asyncio.AbstractEventLoop] | None:
    """The loop factory of ``settings.event_loop`` (None: asyncio's default loop)."""
    if name == "asyncio":
        return None
    import uvloop  # the serve extra installs it; imported only when chosen

    return uvloop.new_event_loop


def _bind(host: str, port: int) -> socket.socket:
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    # proto must say TCP: asyncio sets TCP_NODELAY on accepted sockets only then; without it a
    # keep-alive response written in two parts waits ~40 ms for the client's delayed ACK (measured).
    sock = socket.socket(family, socket.SOCK_STREAM, socket.IPPROTO_TCP)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    sock.bind((host, port))
    sock.listen(LISTEN_BACKLOG)
    return sock


class Service:
    """Both front ends over one engine.  ``await run()`` serves until stopped."""

    def __init__(self, settings: Settings) -> None:
        self.settings = settings
        # Requests run in parallel threads; OpenCV's own pool would only oversubscribe the cores
        # (measured: framing a 640x480 frame 5.8 ms with OpenCV's 2 threads, 3.5 ms with 1).
        cv2.setNumThreads(1)
        self.tls = server_tls(settings)
        self.tokens = Tokens.from_settings(settings)
        self.metrics = Metrics()
        self.budget = budget_for(settings, raise_file_limit())  # before anything holds a descriptor
        self.guard = connection_guard(settings, self.budget.http, self.metrics)
        self.engine = Engine(find_models(settings.models_dir), engine_config(settings), self.metrics)
        self.pipeline = RequestPipeline(self.engine, settings, self.metrics)
        self.app = create_app(self.pipeline, self.metrics, self.tokens)
        self.http_port = 0
        self.grpc_port = 0
        self.listening = threading.Event()  # set once both ports are bound (for callers in other threads)
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stop: asyncio.Event | None = None

    def request_stop(self) -> None:
        """Begin the graceful stop (thread-safe)."""
        if self._loop is not None and self._stop is not None and not self._loop.is_closed():
            self._loop.call_soon_threadsafe(self._stop.set)

    def serve(self, handle_signals: bool = True) -> None:
        """Block in :meth:`run` on the event loop the settings name (uvloop by default)."""
        with asyncio.Runner(loop_factory=event_loop_factory(self.settings.event_loop)) as runner:
            runner.run(self.run(handle_signals))

    async def run(self, handle_signals: bool = True) -> None:
        """Serve until :meth:`request_stop` or SIGTERM/SIGINT (``handle_signals``), then drain and stop."""
        s = self.settings
        self._loop = asyncio.get_running_loop()
        self._stop = asyncio.Event()
        if handle_signals:
            for sig in STOP_SIGNALS:
                self._loop.add_signal_handler(sig, self._stop.set)
        sock = _bind(s.host, s.http_port)
        self.http_port = sock.getsockname()[1]
        grpc_server, self.grpc_port = create_server(f"{s.host}:{s.grpc_port}", self.pipeline, self.metrics,
                                                    self.tokens, self.tls)
        config = uvicorn.Config(self.app, http=self.guard.protocol_factory(), log_config=None, access_log=False,
                                lifespan="off",
                                timeout_graceful_shutdown=max(s.shutdown_grace_s, LISTENER_CLOSE_S),
                                **(self.tls.uvicorn_options() if self.tls else {}))
        http = _Uvicorn(config)
        await grpc_server.start()
        http_task = asyncio.create_task(http.serve(sockets=[sock]))
        while not http.started and not http_task.done():
            await asyncio.sleep(HTTP_POLL_S)
        if http_task.done():
            await grpc_server.stop(None)
            http_task.result()
            raise RuntimeError("the HTTP server did not start")
        log.info("listening: HTTP on %s://%s:%d (docs at /docs), gRPC on %s:%d",
                 "https" if self.tls else "http", s.host, self.http_port, s.host, self.grpc_port)
        self._log_security()
        log.info("connections: %s; one address may hold %d HTTP (exempt: %s); a request must arrive within "
                 "%.0f s (headers) and %.0f s + %d KiB/s (body)", self.budget.describe(), self.guard.peer_cap,
                 ", ".join(s.peer_cap_exempt) or "none", s.header_timeout_s, s.body_timeout_s,
                 s.body_min_rate_bytes_s // 1024)
        log.info("event loop %s.%s; GIL switch interval %.2f ms", type(self._loop).__module__,
                 type(self._loop).__name__, sys.getswitchinterval() * MS)
        self.listening.set()
        loading = asyncio.create_task(asyncio.to_thread(self.engine.start))
        stop = asyncio.create_task(self._stop.wait())
        try:
            await asyncio.wait({loading, stop}, return_when=asyncio.FIRST_COMPLETED)
            if loading.done():
                loading.result()
                await self.pipeline.warm_up()
                self.metrics.ready.set(1)
                log.info("ready: models %s", ", ".join(f"{i.alias}={i.name}@{i.version}"
                                                       for i in self.engine.models.values()))
                await stop
        finally:
            await self._shutdown(http, http_task, grpc_server, loading)
            stop.cancel()

    def _log_security(self) -> None:
        """What protects the listeners (never a token)."""
        if self.tls is None:
            log.info("security: plaintext HTTP and gRPC (no tls_cert_file)")
        else:
            log.info("security: TLS on both; gRPC client certificates %s", "required (mutual TLS)"
                     if self.tls.client_ca is not None else "not required")
        if self.tokens is None:
            log.info("security: no access tokens: anyone who reaches the ports may call /grasps* and gRPC")
        else:
            log.info("security: %d access token(s): /grasps* and gRPC calls (not health, not /metrics) "
                     "need one", len(self.tokens))
            if self.tls is None:
                log.warning("security: access tokens over plaintext can be read by anyone on the path")

    async def _shutdown(self, http: _Uvicorn, http_task: asyncio.Task, grpc_server: grpc.aio.Server,
                        loading: asyncio.Task) -> None:
        started = time.monotonic()
        self.pipeline.draining = True
        self.metrics.ready.set(0)
        log.info("draining: not ready; %d request(s) in flight, grace %.1f s",
                 self.pipeline.in_flight, self.settings.shutdown_grace_s)
        drained = await self.pipeline.drained(self.settings.shutdown_grace_s)
        if not drained:
            log.warning("grace period over with %d request(s) in flight: cancelling them",
                        self.pipeline.in_flight)
        await grpc_server.stop(LISTENER_CLOSE_S)
        http.should_exit = True
        await http_task
        with contextlib.suppress(Exception):  # a failed load was reported by run()
            await loading
        await asyncio.to_thread(self.engine.close)
        self.pipeline.close()
        self.guard.close()
        log.info("stopped in %.2f s", time.monotonic() - started)
