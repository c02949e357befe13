"""The robot client trusts only its service: TLS handshakes on loopback with throwaway CAs, frame ids echoed.

The servers are real gRPC servers (the fake detector of ``robot_testlib``) with certificates made in
the test: the service's own, one from another CA for the same names (the impersonator), and plaintext.
"""

from __future__ import annotations

import time
from pathlib import Path

import grpc
import numpy as np
import pytest
from robot_testlib import CONFIGS, FakeDetector, serve

from robot.cli import main as robot_main
from robot.sources import CallableSource
from robot.streaming import (
    CameraStream,
    GraspClient,
    InsecureSettings,
    ServiceUnavailable,
    StreamSettings,
    UnansweredFrame,
)
from tests.tls_testlib import Pki, make_pki

W, H = 96, 64
SIM_CONFIG = CONFIGS / "sim_fixed_camera.yaml"


@pytest.fixture(scope="module")
def pki(tmp_path_factory: pytest.TempPathFactory) -> Pki:
    return make_pki(tmp_path_factory.mktemp("pki"))


def _credentials(cert: Path, key: Path, client_ca: Path | None = None) -> grpc.ServerCredentials:
    return grpc.ssl_server_credentials([(key.read_bytes(), cert.read_bytes())],
                                       root_certificates=client_ca.read_bytes() if client_ca else None,
                                       require_client_auth=client_ca is not None)


@pytest.fixture()
def server_factory():
    """start(credentials) -> (servicer, 'host:port') of a fake detector; all stopped after the test."""
    servers = []

    def start(credentials: grpc.ServerCredentials | None) -> tuple[FakeDetector, str]:
        servicer = FakeDetector()
        server, port = serve(servicer, credentials=credentials)
        servers.append(server)
        return servicer, f"127.0.0.1:{port}"

    yield start
    for server in servers:
        server.stop(grace=None)


def _source(limit: int | None = None) -> CallableSource:
    count = {"n": 0}

    def grab():
        count["n"] += 1
        if limit is not None and count["n"] > limit:
            return None
        return np.full((H, W, 3), count["n"] % 255, np.uint8), None, None

    return CallableSource(grab, name="tls-cam")


def _settings(target: str, **kw) -> StreamSettings:
    base = dict(target=target, connect_timeout_s=1.0, response_timeout_s=0.5, backoff_initial_s=0.05,
                backoff_max_s=0.2, detect_timeout_s=2.0)
    return StreamSettings(**{**base, **kw})


def _tls(pki: Pki, target: str, **kw) -> StreamSettings:
    return _settings(target, ca_file=str(pki.ca), **kw)


def test_verified_tls_service_answers_unary_and_stream(pki, server_factory):
    servicer, target = server_factory(_credentials(pki.server_cert, pki.server_key))
    with GraspClient(_tls(pki, target)) as client:
        client.wait_ready()
        frame = _source().read()
        det = client.detect(frame)
    assert det.frame_id == frame.frame_id and len(det) == 3
    with CameraStream(_source(limit=4), _tls(pki, target)) as stream:
        deadline = time.monotonic() + 5
        while not stream.exhausted and time.monotonic() < deadline:
            time.sleep(0.02)
        assert stream.exhausted and stream.stats.results == 4
        assert stream.latest(max_age_s=5.0) is not None


def test_impersonating_server_with_another_cas_certificate_is_refused(pki, server_factory):
    impostor, target = server_factory(_credentials(pki.other_server_cert, pki.other_server_key))
    with GraspClient(_tls(pki, target)) as client, pytest.raises(ServiceUnavailable, match="verified against"):
        client.wait_ready()
    with GraspClient(_tls(pki, target)) as client, pytest.raises(ServiceUnavailable, match="UNAVAILABLE"):
        client.detect(_source().read())
    with CameraStream(_source(), _tls(pki, target, connect_timeout_s=0.3)) as stream:
        assert stream.wait_result(timeout_s=1.5) is None
        assert "verified against" in stream.stats.last_error and stream.stats.reconnects >= 1
    assert impostor.frame_ids == []  # not one camera frame reached it
    # The same server is trusted by a client that trusts its CA: the refusal above is the CA check.
    with GraspClient(_settings(target, ca_file=str(pki.other_ca))) as client:
        client.wait_ready()


def test_plaintext_server_is_refused_when_tls_is_configured(pki, server_factory):
    plain, target = server_factory(None)
    with GraspClient(_tls(pki, target)) as client, pytest.raises(ServiceUnavailable, match="not reachable"):
        client.wait_ready()
    with GraspClient(_tls(pki, target)) as client, pytest.raises(ServiceUnavailable):
        client.detect(_source().read())
    assert plain.frame_ids == []
    with GraspClient(_settings(target)) as client:  # the same server, plaintext configured: it answers
        client.wait_ready()


def test_mutual_tls_needs_the_robots_certificate(pki, server_factory):
    servicer, target = server_factory(_credentials(pki.server_cert, pki.server_key, client_ca=pki.ca))
    with GraspClient(_tls(pki, target)) as client, pytest.raises(ServiceUnavailable):
        client.detect(_source().read())
    with GraspClient(_tls(pki, target, cert_file=str(pki.other_client_cert),
                          key_file=str(pki.other_client_key))) as client, pytest.raises(ServiceUnavailable):
        client.detect(_source().read())
    assert servicer.frame_ids == []
    with GraspClient(_tls(pki, target, cert_file=str(pki.client_cert), key_file=str(pki.client_key))) as client:
        assert len(client.detect(_source().read())) == 3


def test_token_and_client_certificate_are_never_sent_in_plaintext(pki):
    token = pki.tokens[0]
    with pytest.raises(InsecureSettings, match="needs TLS"):
        GraspClient(_settings("127.0.0.1:1", token=token))
    with pytest.raises(InsecureSettings, match="needs TLS"):
        CameraStream(_source(), _settings("127.0.0.1:1", cert_file=str(pki.client_cert),
                                          key_file=str(pki.client_key)))
    with pytest.raises(InsecureSettings, match="go together"):
        GraspClient(_tls(pki, "127.0.0.1:1", cert_file=str(pki.client_cert)))
    with pytest.raises(InsecureSettings, match="ca_file"):
        GraspClient(_settings("127.0.0.1:1", ca_file=str(pki.ca.with_name("absent.pem"))))
    assert token not in repr(_tls(pki, "x:1", token=token))


def test_results_must_answer_the_frame_sent(pki, server_factory):
    servicer, target = server_factory(_credentials(pki.server_cert, pki.server_key))
    client = GraspClient(_tls(pki, target))

    def other_frame(result):
        result.frame_id += 1

    def younger(result):  # a stale answer passed off as fresh
        result.capture_time_ns += 10**9

    with client:
        for tamper in (other_frame, younger):
            servicer.tamper = tamper
            with pytest.raises(UnansweredFrame, match="not using it"):
                client.detect(_source().read())
        servicer.tamper = None
        assert len(client.detect(_source().read())) == 3


def test_stream_ignores_results_for_frames_it_did_not_send(pki, server_factory):
    servicer, target = server_factory(_credentials(pki.server_cert, pki.server_key))
    answered = {"n": 0}

    def every_other(result):
        answered["n"] += 1
        if answered["n"] % 2 == 0:
            result.capture_time_ns -= 1

    servicer.tamper = every_other
    with CameraStream(_source(limit=6), _tls(pki, target, max_in_flight=1)) as stream:
        deadline = time.monotonic() + 5
        while not stream.exhausted and time.monotonic() < deadline:
            time.sleep(0.02)
        det, frame = stream.latest(max_age_s=5.0)
        assert stream.stats.unanswered_refused == 3 and stream.stats.results == 6
    assert det.frame_id == servicer.frame_ids[4] and det.capture_time_ns == frame.stamp_ns  # the 5th: the last true one


def test_cli_refuses_an_impersonator_and_plaintext_tokens(pki, server_factory, monkeypatch, capsys):
    _, target = server_factory(_credentials(pki.other_server_cert, pki.other_server_key))
    monkeypatch.setenv("ROBOT_SERVICE_CA_FILE", str(pki.ca))
    monkeypatch.setenv("ROBOT_CONNECT_TIMEOUT_S", "0.5")
    args = ["pick", "--sim", "--config", str(SIM_CONFIG), "--service", target, "--trials", "1"]
    assert robot_main(args) == 3  # service unavailable: nothing moved
    monkeypatch.delenv("ROBOT_SERVICE_CA_FILE")
    monkeypatch.setenv("ROBOT_TOKEN", pki.tokens[0])
    assert robot_main(args) == 2  # a token without TLS is a configuration error
    out = capsys.readouterr()
    assert pki.tokens[0] not in out.out + out.err
