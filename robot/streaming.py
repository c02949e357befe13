"""gRPC client of the grasp service: unary ``Detect`` and one ``DetectStream`` per camera.

A :class:`CameraStream` keeps one stream open per camera with keepalive pings, a
deadline on the stream and on every frame's answer, and reconnects with
jittered exponential backoff.  :meth:`CameraStream.latest` never hands out a
result older than the age limit.

Trust (docs/ROBOT.md#security): with ``ca_file`` the channel is TLS and the service must present a
certificate that chains to that CA, else nothing connects (a plaintext or impersonating server is
refused); ``cert_file``/``key_file`` add the client certificate of mutual TLS and ``token`` the
``authorization: Bearer`` metadata (only ever over TLS).  A result is used only if it answers a frame
this client sent and still waits for: same ``frame_id`` and the same ``capture_time_ns``, so its age is
reckoned from this client's own capture stamp, whatever the server claims.
"""

from __future__ import annotations

import logging
import random
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import grpc
from grpc_health.v1 import health_pb2, health_pb2_grpc

from grasp_rpc.v1 import grasp_pb2, grasp_pb2_grpc
from robot.detections import GraspCandidates, from_result
from robot.sources import CapturedFrame, FrameSource, encode_image

__all__ = ["StreamSettings", "ServiceUnavailable", "UnansweredFrame", "InsecureSettings", "GraspClient",
           "CameraStream", "channel_options", "channel_credentials", "open_channel", "answers"]

LOG = logging.getLogger(__name__)
MS = 1000


class ServiceUnavailable(RuntimeError):
    """The grasp service could not be reached or did not answer in time."""


class UnansweredFrame(ServiceUnavailable):
    """A result that does not answer the frame it claims to (another frame id or capture time)."""


class InsecureSettings(ValueError):
    """Security settings that do not hold together (e.g. a token without TLS) or unreadable files."""


DETECT_TIMEOUT_S = 5.0  # deadline of one unary Detect (the robot's settings default to it too)
HEALTH_POLL_S = 0.2  # between grpc.health.v1 checks while the service loads its models
CONNECT_TIMEOUT_S = 3.0  # wait for the channel to be ready


@dataclass(frozen=True)
class StreamSettings:
    """Connection behaviour (seconds unless stated)."""

    target: str = "localhost:50051"
    model: str = "multi"
    top_k: int = 10
    min_score: float = 0.0
    object: str = ""
    rule: str = ""  # with object: the service's grasp rule (highest_score / nearest_centroid); "": its default
    detect_timeout_s: float = DETECT_TIMEOUT_S
    stream_deadline_s: float = 600.0
    response_timeout_s: float = 3.0
    connect_timeout_s: float = CONNECT_TIMEOUT_S
    keepalive_time_s: float = 20.0
    keepalive_timeout_s: float = 10.0
    backoff_initial_s: float = 0.2
    backoff_max_s: float = 5.0
    backoff_factor: float = 2.0
    backoff_jitter: float = 0.2
    max_in_flight: int = 2
    max_fps: float = 0.0
    image_format: str = ".jpg"
    scale: float = 0.0  # network px per frame px; 0: the service's default (the model's object scale)
    # Security: TLS verified against ca_file ("": plaintext), mutual TLS, a bearer token (never in repr).
    ca_file: str = ""  # PEM CA the service's certificate must chain to
    cert_file: str = ""  # PEM client certificate (mutual TLS), with key_file
    key_file: str = ""
    server_name: str = ""  # name to verify in the service's certificate; "": the target's host
    token: str = field(default="", repr=False)


def channel_options(s: StreamSettings) -> list[tuple[str, int]]:
    """Keepalive and reconnect channel arguments (values the service is configured to accept)."""
    return [
        ("grpc.keepalive_time_ms", int(s.keepalive_time_s * MS)),
        ("grpc.keepalive_timeout_ms", int(s.keepalive_timeout_s * MS)),
        ("grpc.keepalive_permit_without_calls", 1),
        ("grpc.http2.max_pings_without_data", 0),
        ("grpc.initial_reconnect_backoff_ms", int(s.backoff_initial_s * MS)),
        ("grpc.max_reconnect_backoff_ms", int(s.backoff_max_s * MS)),
    ]


def _read(path: str, what: str) -> bytes:
    try:
        return Path(path).read_bytes()
    except OSError as e:
        raise InsecureSettings(f"{what} {path}: {e.strerror or e}") from None


def channel_credentials(s: StreamSettings) -> grpc.ChannelCredentials | None:
    """TLS credentials verifying the service against ``s.ca_file`` (with the client certificate and the
    token where set); None (plaintext, with a warning) without ``ca_file``.  :class:`InsecureSettings`
    when the settings do not hold together or a file cannot be read."""
    if not s.ca_file:
        if s.token or s.cert_file or s.key_file:
            raise InsecureSettings("a token or client certificate needs TLS: set the service's CA (ca_file); "
                                   "refusing to send them in plaintext")
        LOG.warning("plaintext channel to the grasp service at %s: anything on the network can answer as the "
                    "service; set the service's CA to verify it", s.target)
        return None
    if bool(s.cert_file) != bool(s.key_file):
        raise InsecureSettings("cert_file and key_file go together (mutual TLS)")
    creds = grpc.ssl_channel_credentials(
        root_certificates=_read(s.ca_file, "ca_file"),
        private_key=_read(s.key_file, "key_file") if s.key_file else None,
        certificate_chain=_read(s.cert_file, "cert_file") if s.cert_file else None)
    if s.token:
        creds = grpc.composite_channel_credentials(creds, grpc.access_token_call_credentials(s.token))
    return creds


def open_channel(s: StreamSettings, creds: grpc.ChannelCredentials | None) -> grpc.Channel:
    """A channel to ``s.target``: TLS with ``creds`` (from :func:`channel_credentials`), else plaintext."""
    options = channel_options(s)
    if creds is None:
        return grpc.insecure_channel(s.target, options=options)
    if s.server_name:
        options.append(("grpc.ssl_target_name_override", s.server_name))
    return grpc.secure_channel(s.target, creds, options=options)


def _not_reachable(s: StreamSettings) -> str:
    why = (" over TLS verified against its CA (a plaintext server, a server certificate another CA signed, "
           "or a client certificate the server wants and did not get never connects)" if s.ca_file else "")
    return f"grasp service at {s.target} not reachable{why} within {s.connect_timeout_s} s"


def answers(det: GraspCandidates, frame: CapturedFrame) -> bool:
    """Whether ``det`` is the result of ``frame``: its frame id and capture time echoed."""
    return det.frame_id == frame.frame_id and det.capture_time_ns == frame.stamp_ns


def _request(frame: CapturedFrame, s: StreamSettings) -> grasp_pb2.Frame:
    return grasp_pb2.Frame(
        frame_id=frame.frame_id,
        capture_time_ns=frame.stamp_ns,
        image=encode_image(frame.image, s.image_format),
        model=s.model,
        top_k=s.top_k,
        min_score=s.min_score,
        object=s.object,
        rule=s.rule,
        scale=s.scale,
    )


class GraspClient:
    """Unary ``Detect`` calls with a deadline; raises :class:`ServiceUnavailable` with the reason."""

    def __init__(self, settings: StreamSettings) -> None:
        self.settings = settings
        self._channel = open_channel(settings, channel_credentials(settings))
        self._stub = grasp_pb2_grpc.GraspDetectorStub(self._channel)

    def wait_ready(self) -> None:
        """Block until the channel connects and the service serves, or raise :class:`ServiceUnavailable`.

        The service listens before its models are loaded and answers UNAVAILABLE until they are, so this also
        waits for ``grpc.health.v1`` to say SERVING, within the same ``connect_timeout_s``. A server without
        the health service counts as serving once connected.
        """
        s = self.settings
        deadline = time.monotonic() + s.connect_timeout_s
        try:
            grpc.channel_ready_future(self._channel).result(timeout=s.connect_timeout_s)
        except grpc.FutureTimeoutError as e:
            raise ServiceUnavailable(_not_reachable(s)) from e
        health = health_pb2_grpc.HealthStub(self._channel)
        while True:
            try:
                reply = health.Check(health_pb2.HealthCheckRequest(), timeout=max(deadline - time.monotonic(), 0.1))
            except grpc.RpcError as e:
                if e.code() == grpc.StatusCode.UNIMPLEMENTED:
                    return
                raise ServiceUnavailable(f"health check on {s.target} failed: {e.code().name}: {e.details()}") from e
            if reply.status == health_pb2.HealthCheckResponse.SERVING:
                return
            if time.monotonic() + HEALTH_POLL_S > deadline:
                raise ServiceUnavailable(f"grasp service at {s.target} connected but not serving within "
                                         f"{s.connect_timeout_s} s (still loading its models?)")
            time.sleep(HEALTH_POLL_S)

    def detect(self, frame: CapturedFrame) -> GraspCandidates:
        """One frame -> its ranked grasps; :class:`UnansweredFrame` if the result is another frame's."""
        try:
            result = self._stub.Detect(
                _request(frame, self.settings), timeout=self.settings.detect_timeout_s, wait_for_ready=False
            )
        except grpc.RpcError as e:
            raise ServiceUnavailable(f"Detect on {self.settings.target} failed: {e.code().name}: {e.details()}") from e
        det = from_result(result)
        if not answers(det, frame):
            raise UnansweredFrame(f"{self.settings.target} answered frame {det.frame_id} captured at "
                                  f"{det.capture_time_ns} ns for frame {frame.frame_id} captured at "
                                  f"{frame.stamp_ns} ns: not using it")
        return det

    def close(self) -> None:
        self._channel.close()

    def __enter__(self) -> GraspClient:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


@dataclass
class StreamStats:
    frames_sent: int = 0
    results: int = 0
    reconnects: int = 0
    stale_refused: int = 0
    unanswered_refused: int = 0  # results for no frame in flight, or with another capture time
    frame_errors: int = 0
    last_error: str = ""
    errors: list[str] = field(default_factory=list)


class CameraStream:
    """One ``DetectStream`` for one camera, kept alive in a background thread.

    ``latest(max_age_s)`` returns ``(GraspCandidates, CapturedFrame)`` of the newest result
    whose frame is at most ``max_age_s`` old, else ``None``.
    """

    def __init__(self, source: FrameSource, settings: StreamSettings, name: str | None = None) -> None:
        self.source = source
        self.settings = settings
        self.name = name or source.name
        self.stats = StreamStats()
        self._creds = channel_credentials(settings)  # checked here, not in the thread
        self._stop = threading.Event()
        self._exhausted = threading.Event()
        self._source_done = threading.Event()
        self._cond = threading.Condition()
        self._pending: dict[int, tuple[CapturedFrame, float]] = {}
        self._latest: tuple[GraspCandidates, CapturedFrame] | None = None
        self._call = None
        self._cancel_reason = ""
        self._thread = threading.Thread(target=self._run, name=f"stream-{self.name}", daemon=True)
        self._connected = threading.Event()

    # --- public -------------------------------------------------------------------------------
    def start(self) -> CameraStream:
        self._thread.start()
        return self

    def stop(self, timeout_s: float = 5.0) -> None:
        """End the stream and join the thread."""
        self._stop.set()
        with self._cond:
            self._cond.notify_all()
        call = self._call
        if call is not None:
            call.cancel()
        self._thread.join(timeout_s)

    @property
    def exhausted(self) -> bool:
        """The source ended and every sent frame was answered (or the stream closed)."""
        return self._exhausted.is_set()

    def latest(self, max_age_s: float) -> tuple[GraspCandidates, CapturedFrame] | None:
        """Newest result not older than ``max_age_s`` (by capture time), else ``None``."""
        with self._cond:
            item = self._latest
        if item is None:
            return None
        if item[0].age_s() > max_age_s:
            self.stats.stale_refused += 1
            return None
        return item

    def wait_result(self, after_frame: int = 0, timeout_s: float = 5.0) -> tuple[GraspCandidates, CapturedFrame] | None:
        """Block until a result for a frame newer than ``after_frame`` arrives (or the timeout)."""
        with self._cond:
            self._cond.wait_for(
                lambda: (
                    (self._latest is not None and self._latest[0].frame_id > after_frame)
                    or self._stop.is_set()
                    or self._exhausted.is_set()
                ),
                timeout=timeout_s,
            )
            item = self._latest
        return item if item is not None and item[0].frame_id > after_frame else None

    def __enter__(self) -> CameraStream:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    # --- internals -----------------------------------------------------------------------------
    def _requests(self):
        """Frames from the source, at most ``max_in_flight`` unanswered, watching the answer deadline."""
        s = self.settings
        period = 1.0 / s.max_fps if s.max_fps > 0 else 0.0
        last_send = 0.0
        while not self._stop.is_set():
            with self._cond:
                while len(self._pending) >= s.max_in_flight and not self._stop.is_set():
                    oldest = min(t for _, t in self._pending.values())
                    waited = time.monotonic() - oldest
                    if waited > s.response_timeout_s:
                        self._fail(f"no result within {s.response_timeout_s} s of a frame; reconnecting")
                        return
                    self._cond.wait(timeout=s.response_timeout_s - waited)
            if self._stop.is_set():
                return
            if period:
                time.sleep(max(0.0, last_send + period - time.monotonic()))
            frame = self.source.read()
            if frame is None:
                self._source_done.set()
                return
            last_send = time.monotonic()
            with self._cond:
                self._pending[frame.frame_id] = (frame, last_send)
            self.stats.frames_sent += 1
            yield _request(frame, s)

    def _fail(self, reason: str) -> None:
        """Cancel the current call; ``_run`` records ``reason`` and reconnects."""
        self._cancel_reason = reason
        call = self._call
        if call is not None:
            call.cancel()

    def _on_result(self, result) -> None:
        det = from_result(result)
        with self._cond:
            item = self._pending.pop(det.frame_id, None)
            genuine = item is not None and answers(det, item[0])
            if genuine:
                # frames the server dropped in favour of newer ones will never be answered
                for fid in [f for f in self._pending if f < det.frame_id]:
                    del self._pending[fid]
            if genuine and not det.error:
                self._latest = (det, item[0])
            self._cond.notify_all()
        self.stats.results += 1
        if not genuine:
            self.stats.unanswered_refused += 1
            self._note_error(f"a result for frame {det.frame_id} captured at {det.capture_time_ns} ns answers no "
                             "frame in flight (frame id and capture time): not using it")
            return
        if det.error:
            self.stats.frame_errors += 1
            self.stats.last_error = f"frame {det.frame_id}: {det.error}"
            LOG.warning("%s: the service could not serve frame %d: %s", self.name, det.frame_id, det.error)

    def _run(self) -> None:
        s = self.settings
        delay = s.backoff_initial_s
        while not self._stop.is_set() and not self._exhausted.is_set():
            channel = open_channel(s, self._creds)
            got_result = False
            try:
                grpc.channel_ready_future(channel).result(timeout=s.connect_timeout_s)
                self._connected.set()
                stub = grasp_pb2_grpc.GraspDetectorStub(channel)
                self._call = stub.DetectStream(self._requests(), timeout=s.stream_deadline_s)
                for result in self._call:
                    got_result = True
                    delay = s.backoff_initial_s
                    self._on_result(result)
                if self._source_done.is_set():
                    self._exhausted.set()
                    break
            except grpc.FutureTimeoutError:
                self._note_error(_not_reachable(s))
            except grpc.RpcError as e:
                if self._stop.is_set():
                    break
                if e.code() == grpc.StatusCode.CANCELLED and self._cancel_reason:
                    self._note_error(self._cancel_reason)
                elif e.code() == grpc.StatusCode.DEADLINE_EXCEEDED and got_result:
                    LOG.info("%s: stream deadline reached, reopening", self.name)
                else:
                    self._note_error(f"stream error {e.code().name}: {e.details()}")
            finally:
                self._call = None
                self._cancel_reason = ""
                channel.close()
                with self._cond:
                    self._pending.clear()
                    self._cond.notify_all()
            if self._source_done.is_set():
                self._exhausted.set()
            if self._stop.is_set() or self._exhausted.is_set():
                break
            self.stats.reconnects += 1
            sleep = delay * (1 + random.uniform(-s.backoff_jitter, s.backoff_jitter))
            LOG.info("%s: reconnecting in %.2f s", self.name, sleep)
            self._stop.wait(sleep)
            delay = min(delay * s.backoff_factor, s.backoff_max_s)
        with self._cond:
            self._cond.notify_all()

    def _note_error(self, reason: str) -> None:
        LOG.warning("%s: %s", self.name, reason)
        self.stats.last_error = reason
        self.stats.errors.append(reason)
