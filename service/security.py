"""Transport security of both front ends: TLS material from the settings and the one bearer-token check.

* :func:`server_tls` reads the certificate, key and (mutual TLS on gRPC) client CA named in the
  settings once, at start-up, and checks that key and certificate belong together.
* :class:`Tokens` holds the accepted bearer tokens (``access_tokens`` and ``access_tokens_file``);
  the file is re-read within :data:`RELOAD_CHECK_S` of a change, so a rotated Kubernetes Secret
  takes effect without a restart.
* :func:`check_token` is the one check, used by the FastAPI dependency on ``/grasps*`` and by the
  gRPC interceptor (:class:`TokenInterceptor`) on every call except ``grpc.health.v1``.

Tokens are compared as SHA-256 digests with :func:`hmac.compare_digest`, against every accepted
token, so the time taken says nothing about a token's content or length.  No token is ever logged,
put in an error message or in a metric label.
"""

from __future__ import annotations

import hashlib
import hmac
import logging
import os
import re
import ssl
import time
from collections.abc import Awaitable, Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import grpc

from service.errors import ErrorKind, ServiceError
from service.metrics import Metrics
from service.settings import Settings

log = logging.getLogger("service.security")

BEARER = "bearer"
AUTHORIZATION = "authorization"  # the HTTP header and the gRPC metadata key (lower case, as gRPC requires)
TOKEN_MIN_CHARS = 16
# RFC 6750 b64token: what may follow "Bearer " (and what gRPC metadata can carry).
TOKEN_CHARS = re.compile(r"[A-Za-z0-9\-._~+/]+=*")
RELOAD_CHECK_S = 1.0
# Calls that stay open without a token: probes and load balancers ask it (like HTTP's /v2/health/*).
OPEN_GRPC_PREFIX = "/grpc.health.v1.Health/"
MISSING = "missing bearer token: send the header Authorization: Bearer <token>"
WRONG = "invalid bearer token"


def _digest(token: str | bytes) -> bytes:
    return hashlib.sha256(token.encode() if isinstance(token, str) else token).digest()


def parse_tokens(text: str, source: str) -> list[str]:
    """Tokens from ``text``: one per line, or comma-separated; blank lines and ``#`` comments skipped.

    ValueError names ``source`` and the line, never the token.
    """
    tokens = []
    for n, line in enumerate(text.splitlines(), 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        for token in (t.strip() for t in line.split(",")):
            if not token:
                continue
            if not TOKEN_CHARS.fullmatch(token):
                raise ValueError(f"{source} line {n}: a token may hold only letters, digits and -._~+/ "
                                 "(then =), as after 'Bearer '")
            if len(token) < TOKEN_MIN_CHARS:
                raise ValueError(f"{source} line {n}: a token must be at least {TOKEN_MIN_CHARS} characters "
                                 "(e.g. python -c 'import secrets; print(secrets.token_urlsafe(32))')")
            tokens.append(token)
    return tokens


class Tokens:
    """The accepted bearer tokens: fixed ones from the settings plus a file's, re-read when it changes.

    A file that disappears, cannot be read or holds a bad token is an error in the log, and its
    tokens stop being accepted until it is fixed (fail closed); the fixed tokens stay valid.
    """

    def __init__(self, fixed: Sequence[str] = (), path: Path | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self._fixed = tuple(_digest(t) for t in fixed)
        self._path = path
        self._clock = clock
        self._file: tuple[bytes, ...] = ()
        self._stamp: tuple[int, ...] | None = None
        self._checked = float("-inf")
        if path is not None:
            self._file = tuple(_digest(t) for t in parse_tokens(path.read_text(encoding="utf-8"), str(path)))
            self._stamp = self._file_stamp()
            self._checked = clock()
        if not self._fixed and not self._file:
            raise ValueError("access tokens are configured but none was given "
                             f"({path if path is not None else 'access_tokens'} is empty)")

    @classmethod
    def from_settings(cls, settings: Settings) -> Tokens | None:
        """The settings' tokens; None when neither ``access_tokens`` nor ``access_tokens_file`` is set."""
        if settings.access_tokens is None and settings.access_tokens_file is None:
            return None
        fixed = ([] if settings.access_tokens is None
                 else parse_tokens(settings.access_tokens.get_secret_value(), "access_tokens"))
        return cls(fixed, settings.access_tokens_file)

    def __len__(self) -> int:
        return len(self._fixed) + len(self._file)

    def _file_stamp(self) -> tuple[int, ...]:
        st = os.stat(self._path)  # follows symlinks: a Kubernetes Secret update swaps the target
        return st.st_dev, st.st_ino, st.st_mtime_ns, st.st_size

    def _reload(self) -> None:
        now = self._clock()
        if self._path is None or now - self._checked < RELOAD_CHECK_S:
            return
        self._checked = now
        try:
            stamp = self._file_stamp()
            if stamp == self._stamp:
                return
            tokens = parse_tokens(self._path.read_text(encoding="utf-8"), str(self._path))
        except (OSError, ValueError) as e:
            if self._stamp is not None:
                log.error("access tokens file unusable, its tokens are refused until fixed: %s", e)
            self._file, self._stamp = (), None
            return
        self._file, self._stamp = tuple(_digest(t) for t in tokens), stamp
        log.info("access tokens file changed: %d token(s) from %s", len(tokens), self._path)

    def accepts(self, token: str) -> bool:
        """Whether ``token`` is one of the accepted tokens (constant time in its content)."""
        self._reload()
        candidate = _digest(token)
        ok = False
        for known in self._fixed + self._file:
            ok |= hmac.compare_digest(candidate, known)
        return ok


def check_token(tokens: Tokens | None, authorization: Sequence[str]) -> None:
    """Raise UNAUTHENTICATED unless ``authorization`` (the header's values) is one ``Bearer <token>``
    with an accepted token; nothing to check when ``tokens`` is None (tokens off)."""
    if tokens is None:
        return
    if len(authorization) != 1:
        raise ServiceError(ErrorKind.UNAUTHENTICATED, MISSING if not authorization
                           else "more than one Authorization header")
    scheme, _, token = authorization[0].strip().partition(" ")
    if scheme.lower() != BEARER or not token.strip():
        raise ServiceError(ErrorKind.UNAUTHENTICATED, MISSING)
    if not tokens.accepts(token.strip()):
        raise ServiceError(ErrorKind.UNAUTHENTICATED, WRONG)


@dataclass(frozen=True)
class ServerTls:
    """The server's TLS material, read once at start-up."""

    cert_file: Path
    key_file: Path
    cert_chain: bytes
    private_key: bytes
    client_ca: bytes | None  # gRPC mutual TLS: the CA client certificates must chain to

    def grpc_credentials(self) -> grpc.ServerCredentials:
        """TLS for gRPC; with ``client_ca``, a client without a certificate it signed fails the handshake."""
        return grpc.ssl_server_credentials([(self.private_key, self.cert_chain)],
                                           root_certificates=self.client_ca,
                                           require_client_auth=self.client_ca is not None)

    def uvicorn_options(self) -> dict[str, str]:
        """uvicorn's HTTPS arguments (no client certificates: kubelet probes present none)."""
        return {"ssl_certfile": str(self.cert_file), "ssl_keyfile": str(self.key_file)}


def server_tls(settings: Settings) -> ServerTls | None:
    """The settings' TLS material (None: plaintext); ValueError naming the file when it is unusable."""
    if settings.tls_cert_file is None or settings.tls_key_file is None:
        return None
    cert, key = settings.tls_cert_file, settings.tls_key_file
    try:
        ssl.create_default_context(ssl.Purpose.CLIENT_AUTH).load_cert_chain(cert, key)
    except ssl.SSLError as e:
        raise ValueError(f"tls_cert_file {cert} / tls_key_file {key}: not a PEM certificate and its key "
                         f"({e.reason or e})") from None
    client_ca = None
    if settings.grpc_client_ca_file is not None:
        client_ca = settings.grpc_client_ca_file.read_bytes()
        try:
            ssl.create_default_context(cadata=client_ca.decode("ascii", "replace"))
        except ssl.SSLError as e:
            raise ValueError(f"grpc_client_ca_file {settings.grpc_client_ca_file}: no PEM CA certificate "
                             f"({e.reason or e})") from None
    return ServerTls(cert, key, cert.read_bytes(), key.read_bytes(), client_ca)


def _refusal(handler: grpc.RpcMethodHandler, err: ServiceError) -> grpc.RpcMethodHandler:
    """A handler of the same shape as ``handler`` that aborts with ``err`` (the request is not parsed)."""

    async def abort(_request: object, context: grpc.aio.ServicerContext) -> None:
        await context.abort(err.grpc_code, err.message)

    if handler.unary_unary:
        return grpc.unary_unary_rpc_method_handler(abort)
    if handler.unary_stream:
        return grpc.unary_stream_rpc_method_handler(abort)
    if handler.stream_unary:
        return grpc.stream_unary_rpc_method_handler(abort)
    return grpc.stream_stream_rpc_method_handler(abort)


class TokenInterceptor(grpc.aio.ServerInterceptor):
    """:func:`check_token` on the ``authorization`` metadata of every call but ``grpc.health.v1``."""

    def __init__(self, tokens: Tokens, metrics: Metrics) -> None:
        self.tokens = tokens
        self.metrics = metrics

    async def intercept_service(
        self, continuation: Callable[[grpc.HandlerCallDetails], Awaitable[grpc.RpcMethodHandler]],
        details: grpc.HandlerCallDetails,
    ) -> grpc.RpcMethodHandler:
        started = time.monotonic()
        handler = await continuation(details)
        if handler is None or details.method.startswith(OPEN_GRPC_PREFIX):
            return handler
        values = [v for k, v in (details.invocation_metadata or ()) if k == AUTHORIZATION]
        try:
            check_token(self.tokens, [v.decode("latin-1") if isinstance(v, bytes) else v for v in values])
        except ServiceError as err:
            self.metrics.rejections.labels(err.kind.value).inc()
            self.metrics.request_seconds.labels("grpc", details.method, err.grpc_code.name).observe(
                time.monotonic() - started)
            return _refusal(handler, err)
        return handler
