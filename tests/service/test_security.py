"""TLS, mutual TLS and bearer tokens on the real service: handshakes on loopback with a CA made here.

Two services: ``secure`` (TLS, mutual TLS on gRPC, tokens from a file that the tests rotate) and
``tls_only`` (TLS without client certificates, one token from the ``access_tokens`` setting).
Everything they log is collected and searched for the tokens at the end.
"""

from __future__ import annotations

import logging
import ssl
import time
from collections.abc import Iterator
from pathlib import Path

import grpc
import httpx
import pytest
from grpc_health.v1 import health_pb2, health_pb2_grpc
from grpc_reflection.v1alpha import reflection_pb2, reflection_pb2_grpc
from pydantic import ValidationError
from service_testlib import Running, camera_frame, encode, make_settings, running

from grasp_rpc.v1 import grasp_pb2, grasp_pb2_grpc
from robot.sources import CallableSource
from robot.streaming import GraspClient, ServiceUnavailable, StreamSettings
from service.app import Service
from service.errors import ServiceError
from service.security import RELOAD_CHECK_S, Tokens, check_token, parse_tokens
from tests.tls_testlib import Pki, make_pki

JPEG = encode(camera_frame(160, 120))
ROTATED = "rotated-token-" + "x" * 24
TIMEOUT_S = 10


class _Collect(logging.Handler):
    def __init__(self) -> None:
        super().__init__(logging.DEBUG)
        self.lines: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.lines.append(self.format(record))


@pytest.fixture(scope="module")
def logs() -> Iterator[_Collect]:
    handler = _Collect()
    root = logging.getLogger()
    old = root.level
    root.addHandler(handler)
    root.setLevel(logging.DEBUG)
    yield handler
    root.removeHandler(handler)
    root.setLevel(old)


@pytest.fixture(scope="module")
def pki(tmp_path_factory: pytest.TempPathFactory) -> Pki:
    return make_pki(tmp_path_factory.mktemp("pki"))


@pytest.fixture(scope="module")
def tokens_file(pki: Pki, tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("secrets") / "tokens"
    path.write_text(f"# robots\n{pki.tokens[0]}\n\n{pki.tokens[1]}\n")
    return path


@pytest.fixture(scope="module")
def secure(models_dir: Path, pki: Pki, tokens_file: Path, logs: _Collect) -> Iterator[Running]:
    settings = make_settings(models_dir, tls_cert_file=pki.server_cert, tls_key_file=pki.server_key,
                             grpc_client_ca_file=pki.ca, access_tokens_file=tokens_file)
    with running(settings, ca=pki.ca) as run:
        yield run


@pytest.fixture(scope="module")
def tls_only(models_dir: Path, pki: Pki, logs: _Collect) -> Iterator[Running]:
    settings = make_settings(models_dir, tls_cert_file=pki.server_cert, tls_key_file=pki.server_key,
                             access_tokens=ROTATED)
    with running(settings, ca=pki.ca) as run:
        yield run


def _https(run: Running, pki: Pki, ca: Path | None = None) -> httpx.Client:
    return httpx.Client(base_url=run.url, verify=ssl.create_default_context(cafile=ca or pki.ca), timeout=TIMEOUT_S)


def _post(client: httpx.Client, token: str | None, path: str = "/grasps") -> httpx.Response:
    headers = {"content-type": "image/jpeg"}
    if token is not None:
        headers["authorization"] = f"Bearer {token}"
    return client.post(path, content=JPEG, headers=headers)


def _channel(run: Running, pki: Pki, ca: Path | None = None, client_cert: bool = True,
             other_client: bool = False) -> grpc.Channel:
    cert, key = ((pki.other_client_cert, pki.other_client_key) if other_client
                 else (pki.client_cert, pki.client_key))
    creds = grpc.ssl_channel_credentials((ca or pki.ca).read_bytes(),
                                         key.read_bytes() if client_cert else None,
                                         cert.read_bytes() if client_cert else None)
    return grpc.secure_channel(run.grpc_target, creds)


def _detect(channel: grpc.Channel, token: str | None) -> grpc.StatusCode:
    md = (("authorization", f"Bearer {token}"),) if token is not None else ()
    try:
        grasp_pb2_grpc.GraspDetectorStub(channel).Detect(grasp_pb2.Frame(frame_id=7, image=JPEG), timeout=TIMEOUT_S,
                                                         metadata=md)
    except grpc.RpcError as e:
        return e.code()
    return grpc.StatusCode.OK


def _stream(channel: grpc.Channel, token: str | None) -> tuple[grpc.StatusCode, list[int]]:
    md = (("authorization", f"Bearer {token}"),) if token is not None else ()
    call = grasp_pb2_grpc.GraspDetectorStub(channel).DetectStream(
        iter([grasp_pb2.Frame(frame_id=i, image=JPEG) for i in (1, 2)]), timeout=TIMEOUT_S, metadata=md)
    ids = []
    try:
        for result in call:
            ids.append(result.frame_id)
    except grpc.RpcError as e:
        return e.code(), ids
    return grpc.StatusCode.OK, ids


# --- TLS handshakes ---------------------------------------------------------------------------------------------

def test_https_with_the_right_ca_and_token(secure: Running, pki: Pki):
    assert secure.url.startswith("https://")
    with _https(secure, pki) as client:
        r = _post(client, pki.tokens[0])
        assert r.status_code == 200, r.text
        assert r.json()["grasps"]


def test_plaintext_clients_get_nothing_from_a_tls_server(secure: Running, pki: Pki):
    with pytest.raises(httpx.TransportError):
        httpx.post(secure.url.replace("https://", "http://"), content=JPEG, timeout=TIMEOUT_S,
                   headers={"content-type": "image/jpeg", "authorization": f"Bearer {pki.tokens[0]}"})
    with grpc.insecure_channel(secure.grpc_target) as channel:
        assert _detect(channel, pki.tokens[0]) is grpc.StatusCode.UNAVAILABLE


def test_a_client_trusting_another_ca_refuses_the_server(secure: Running, pki: Pki):
    with _https(secure, pki, ca=pki.other_ca) as client, pytest.raises(httpx.ConnectError, match="CERTIFICATE_VERIFY"):
        client.get("/v2/health/live")
    with _channel(secure, pki, ca=pki.other_ca) as channel:
        assert _detect(channel, pki.tokens[0]) is grpc.StatusCode.UNAVAILABLE


def test_mutual_tls_refuses_grpc_clients_without_a_certificate_the_ca_signed(secure: Running, pki: Pki):
    with _channel(secure, pki, client_cert=False) as channel:
        assert _detect(channel, pki.tokens[0]) is grpc.StatusCode.UNAVAILABLE
    with _channel(secure, pki, other_client=True) as channel:
        assert _detect(channel, pki.tokens[0]) is grpc.StatusCode.UNAVAILABLE
    with _channel(secure, pki) as channel:
        assert _detect(channel, pki.tokens[0]) is grpc.StatusCode.OK


def test_tls_without_mutual_tls_accepts_clients_without_certificates(tls_only: Running, pki: Pki):
    with _channel(tls_only, pki, client_cert=False) as channel:
        assert _detect(channel, ROTATED) is grpc.StatusCode.OK
    with grpc.insecure_channel(tls_only.grpc_target) as channel:
        assert _detect(channel, ROTATED) is grpc.StatusCode.UNAVAILABLE


# --- tokens -------------------------------------------------------------------------------------------------

def test_http_tokens_missing_wrong_and_right(secure: Running, pki: Pki):
    before = secure.metric("grasp_rejections_total", reason="unauthenticated")
    with _https(secure, pki) as client:
        for path in ("/grasps", "/grasps/render"):
            missing = _post(client, None, path)
            assert missing.status_code == 401 and missing.json()["error"]["code"] == "unauthenticated"
            assert missing.headers["www-authenticate"].startswith("Bearer")
            wrong = _post(client, pki.tokens[0][:-1] + ("A" if pki.tokens[0][-1] != "A" else "B"), path)
            assert wrong.status_code == 401 and wrong.json()["error"]["message"] == "invalid bearer token"
            basic = client.post(path, content=JPEG, headers={"content-type": "image/jpeg",
                                                              "authorization": f"Basic {pki.tokens[0]}"})
            assert basic.status_code == 401
        assert _post(client, pki.tokens[1]).status_code == 200  # either token of the file
        assert _post(client, pki.tokens[0], "/grasps/render").headers["content-type"] == "image/png"
    assert secure.metric("grasp_rejections_total", reason="unauthenticated") == before + 6


def test_grpc_tokens_missing_wrong_and_right_on_every_call(secure: Running, pki: Pki):
    before = secure.metric("grasp_rejections_total", reason="unauthenticated")
    with _channel(secure, pki) as channel:
        assert _detect(channel, None) is grpc.StatusCode.UNAUTHENTICATED
        assert _detect(channel, "not-the-token-at-all-0000") is grpc.StatusCode.UNAUTHENTICATED
        assert _stream(channel, None) == (grpc.StatusCode.UNAUTHENTICATED, [])
        assert _stream(channel, pki.tokens[1]) == (grpc.StatusCode.OK, [1, 2])
        assert _detect(channel, pki.tokens[1]) is grpc.StatusCode.OK
        # reflection describes the API: it needs a token too
        refl = reflection_pb2_grpc.ServerReflectionStub(channel)
        with pytest.raises(grpc.RpcError) as err:
            list(refl.ServerReflectionInfo(iter([reflection_pb2.ServerReflectionRequest(list_services="")]),
                                           timeout=TIMEOUT_S))
        assert err.value.code() is grpc.StatusCode.UNAUTHENTICATED
    assert secure.metric("grasp_rejections_total", reason="unauthenticated") == before + 4


def test_health_and_metrics_need_no_token(secure: Running, pki: Pki):
    with _https(secure, pki) as client:
        assert client.get("/v2/health/ready").status_code == 200
        assert client.get("/v2/health/live").status_code == 200
        assert client.get("/metrics").status_code == 200
    with _channel(secure, pki) as channel:
        reply = health_pb2_grpc.HealthStub(channel).Check(health_pb2.HealthCheckRequest(), timeout=TIMEOUT_S)
        assert reply.status == health_pb2.HealthCheckResponse.SERVING


def test_a_rotated_tokens_file_takes_effect_without_a_restart(secure: Running, pki: Pki, tokens_file: Path):
    old, kept = pki.tokens
    with _https(secure, pki) as client, _channel(secure, pki) as channel:
        assert _post(client, ROTATED).status_code == 401
        tmp = tokens_file.with_suffix(".new")  # replaced atomically, as a Kubernetes Secret update does
        tmp.write_text(f"{kept}\n{ROTATED}\n")
        tmp.replace(tokens_file)
        deadline = time.monotonic() + RELOAD_CHECK_S + TIMEOUT_S
        while _post(client, ROTATED).status_code != 200:
            assert time.monotonic() < deadline, "the new token was not accepted"
            time.sleep(0.1)
        assert _post(client, old).status_code == 401
        assert _detect(channel, old) is grpc.StatusCode.UNAUTHENTICATED
        assert _detect(channel, ROTATED) is grpc.StatusCode.OK
        assert _post(client, kept).status_code == 200
        tokens_file.write_text(f"{old}\n{kept}\n")  # back for the other tests
        time.sleep(RELOAD_CHECK_S * 1.5)
        assert _post(client, old).status_code == 200


def test_the_robot_client_over_mutual_tls_with_a_token(secure: Running, pki: Pki):
    frames = CallableSource(lambda: (camera_frame(160, 120), None, None), name="robot-cam")
    base = dict(target=secure.grpc_target, ca_file=str(pki.ca), cert_file=str(pki.client_cert),
                key_file=str(pki.client_key), connect_timeout_s=5.0, detect_timeout_s=TIMEOUT_S, scale=1.0)
    with GraspClient(StreamSettings(**base, token=pki.tokens[0])) as client:
        client.wait_ready()
        frame = frames.read()
        det = client.detect(frame)
        assert det.frame_id == frame.frame_id and len(det) > 0
    with GraspClient(StreamSettings(**base)) as client, pytest.raises(ServiceUnavailable, match="UNAUTHENTICATED"):
        client.detect(frames.read())


def test_no_token_in_logs_metrics_or_errors(secure: Running, tls_only: Running, pki: Pki, logs: _Collect):
    with _https(secure, pki) as client:
        wrong = "wrong-" + pki.tokens[0]
        body = _post(client, wrong).text
        metrics = client.get("/metrics").text
    secrets = (*pki.tokens, ROTATED, "wrong-")
    text = "\n".join(logs.lines)
    assert "access token" in text  # the security lines were collected
    for secret in secrets:
        assert secret not in text and secret not in metrics and secret not in body
    for run in (secure, tls_only):
        assert ROTATED not in repr(run.service.settings) and ROTATED not in str(run.service.settings.model_dump())


# --- configuration --------------------------------------------------------------------------------------------

def test_bad_security_settings_stop_the_start(models_dir: Path, pki: Pki, tmp_path: Path):
    with pytest.raises(ValidationError, match="go together"):
        make_settings(models_dir, tls_cert_file=pki.server_cert)
    with pytest.raises(ValidationError, match="needs tls_cert_file"):
        make_settings(models_dir, grpc_client_ca_file=pki.ca)
    with pytest.raises(ValueError, match="not a PEM certificate and its key"):
        Service(make_settings(models_dir, tls_cert_file=pki.server_cert, tls_key_file=pki.other_server_key))
    with pytest.raises(ValueError, match="no PEM CA"):
        Service(make_settings(models_dir, tls_cert_file=pki.server_cert, tls_key_file=pki.server_key,
                              grpc_client_ca_file=pki.server_key))
    empty = tmp_path / "tokens"
    empty.write_text("# nothing yet\n")
    with pytest.raises(ValueError, match="none was given"):
        Service(make_settings(models_dir, access_tokens_file=empty))
    with pytest.raises(ValueError, match="at least 16") as err:
        Service(make_settings(models_dir, access_tokens="short"))
    assert "short" not in str(err.value)
    with pytest.raises(FileNotFoundError):
        Service(make_settings(models_dir, access_tokens_file=tmp_path / "absent"))


def test_parse_tokens_and_the_check_itself(tmp_path: Path):
    a, b = "a" * 20, "b-._~+/" + "9" * 12 + "=="
    assert parse_tokens(f"# c\n{a}, {b}\n\n", "x") == [a, b]
    with pytest.raises(ValueError, match="line 1: a token may hold only") as err:
        parse_tokens("bad token with spaces x", "x")
    assert "spaces" not in str(err.value)
    tokens = Tokens([a])
    check_token(None, [])  # tokens off: nothing to check
    check_token(tokens, [f"Bearer {a}"])
    check_token(tokens, [f"bearer  {a} "])
    for header in ([], [f"Bearer {b}"], [a], [f"Bearer {a}", f"Bearer {a}"], ["Bearer "], [f"Token {a}"]):
        with pytest.raises(ServiceError) as err:
            check_token(tokens, header)
        assert err.value.http_status == 401 and a not in err.value.message


def test_a_broken_tokens_file_fails_closed(tmp_path: Path):
    now = [0.0]
    path = tmp_path / "tokens"
    a, b = "a" * 20, "b" * 20
    path.write_text(a)
    tokens = Tokens([b], path, clock=lambda: now[0])
    assert tokens.accepts(a) and tokens.accepts(b)
    path.unlink()
    assert tokens.accepts(a)  # not looked at again within RELOAD_CHECK_S
    now[0] += RELOAD_CHECK_S
    assert not tokens.accepts(a) and tokens.accepts(b)  # the file's tokens refused, the fixed one kept
    path.write_text("x")  # a bad token: still refused
    now[0] += RELOAD_CHECK_S
    assert not tokens.accepts(a) and not tokens.accepts("x")
    path.write_text(a + "\n")
    now[0] += RELOAD_CHECK_S
    assert tokens.accepts(a)
