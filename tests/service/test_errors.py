"""The one error table: every kind mapped on both protocols, as the API promises."""

from __future__ import annotations

import re
from pathlib import Path

import grpc

from service.errors import ERROR_TABLE, RETRYABLE, ErrorKind, ServiceError


def test_every_kind_has_one_mapping():
    assert set(ERROR_TABLE) == set(ErrorKind)


def test_the_promised_statuses():
    promised = {
        ErrorKind.BODY_TOO_LARGE: 413, ErrorKind.UNSUPPORTED_MEDIA_TYPE: 415, ErrorKind.BAD_IMAGE: 400,
        ErrorKind.TOO_MANY_PIXELS: 413, ErrorKind.QUEUE_FULL: 429, ErrorKind.DEADLINE_EXCEEDED: 504,
        ErrorKind.NOT_READY: 503, ErrorKind.INVALID_ARGUMENT: 422, ErrorKind.TOO_MANY_CONNECTIONS: 503,
        ErrorKind.REQUEST_TIMEOUT: 408,
    }
    for kind, status in promised.items():
        assert ERROR_TABLE[kind].http_status == status
    assert ERROR_TABLE[ErrorKind.QUEUE_FULL].grpc_code is grpc.StatusCode.RESOURCE_EXHAUSTED
    assert ERROR_TABLE[ErrorKind.DEADLINE_EXCEEDED].grpc_code is grpc.StatusCode.DEADLINE_EXCEEDED
    assert ERROR_TABLE[ErrorKind.NOT_READY].grpc_code is grpc.StatusCode.UNAVAILABLE
    assert ERROR_TABLE[ErrorKind.TOO_MANY_CONNECTIONS].grpc_code is grpc.StatusCode.RESOURCE_EXHAUSTED


def test_error_json_and_retry_after():
    err = ServiceError(ErrorKind.QUEUE_FULL, "full", retry_after_s=3)
    assert err.to_json() == {"error": {"code": "queue_full", "message": "full"}}
    assert err.http_headers() == {"Retry-After": "3"} and err.http_status == 429
    assert ServiceError(ErrorKind.BAD_IMAGE, "x", retry_after_s=3).http_headers() == {}
    assert {ErrorKind.QUEUE_FULL, ErrorKind.NOT_READY, ErrorKind.TOO_MANY_CONNECTIONS} == RETRYABLE


def test_the_docs_table_is_the_code_table():
    doc = (Path(__file__).resolve().parents[2] / "docs" / "SERVICE.md").read_text()
    section = doc.split("## Errors", 1)[1].split("\n## ", 1)[0]
    rows = re.findall(r"^\| `(\w+)` \| (\d{3})[^|]*\| (\w+) \|", section, re.MULTILINE)
    documented = {ErrorKind(code): (int(status), grpc.StatusCode[name]) for code, status, name in rows}
    assert documented == {k: (m.http_status, m.grpc_code) for k, m in ERROR_TABLE.items()}
