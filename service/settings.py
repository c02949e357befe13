"""Typed service settings: defaults, ``GRASP_*`` environment variables, command-line overrides.

Built once in :func:`service.__main__.main` (or by a test) and passed down; nothing
reads the environment at import time.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Literal

from pydantic import Field, SecretStr, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from grasp import manifest

DEFAULT_MODELS_DIR = manifest.SHIPPED_MODELS_DIR  # the repository's models/, found from the package, not the CWD
MIB = 1024 * 1024
CPU_COUNT = os.cpu_count() or 1
# Engine settings a GPU provider gets unless they are set (docs/SERVICE.md "Execution providers"): two
# sessions so one prepares its batch while the other runs, batches of up to 32 within 2 ms, room for
# 32 concurrent streams in the queue, and ranking spread over the host's threads instead of the worker's.
GPU_ENGINE_DEFAULTS = {"sessions": 2, "intra_op_threads": 1, "max_batch": 32, "max_wait_ms": 2.0,
                       "queue_size": 64, "postprocess": "pool"}


class Settings(BaseSettings):
    """Every knob of the service; each can be set as ``GRASP_<NAME>`` (e.g. ``GRASP_HTTP_PORT``)."""

    model_config = SettingsConfigDict(env_prefix="GRASP_", extra="forbid")

    # Listeners
    host: str = Field("0.0.0.0", description="address both servers bind")
    http_port: int = Field(8000, ge=0, le=65535, description="HTTP port (0: any free port)")
    grpc_port: int = Field(50051, ge=0, le=65535, description="gRPC port (0: any free port)")
    models_dir: Path = Field(DEFAULT_MODELS_DIR, description="folder of the ONNX models (those its manifest.json "
                             "lists; without one, every *.onnx)")
    log_level: str = "INFO"

    # Request defaults and limits
    default_model: str | None = Field(
        None, description="model used when a request names none; None: the service default of models_dir's "
        "manifest, else of the shipped one (models/manifest.json: multi)")
    default_top_k: int = Field(5, ge=1)
    max_top_k: int = Field(100, ge=1)
    default_scale: float | None = Field(
        None, gt=0, description="network px per frame px; None: the model's object_scale metadata (0.7)")
    max_body_bytes: int = Field(8 * MIB, ge=1, description="largest accepted upload (HTTP 413 above)")
    max_pixels: int = Field(
        40_000_000, ge=1, description="largest accepted width x height, read from the header (413 above)")
    request_timeout_ms: float = Field(
        10_000, gt=0, description="deadline of a request that sets none (X-Deadline-Ms / gRPC deadline)")

    # Engine (defaults chosen by measurement, see docs/SERVICE.md)
    sessions: int = Field(CPU_COUNT, ge=1,
                          description="parallel onnxruntime sessions (worker threads) per model")
    intra_op_threads: int = Field(1, ge=1, description="onnxruntime intra-op threads per session")
    max_batch: int = Field(1, ge=1, description="largest micro-batch one session runs")
    max_wait_ms: float = Field(
        0.0, ge=0, description="how long a worker waits, from the first queued request, to fill a batch")
    queue_size: int = Field(8, ge=1, description="requests waiting for a session per model (429 above); "
                            "bounds an accepted request's wait to about (queue_size + sessions) service times")
    decode_threads: int = Field(CPU_COUNT, ge=1, description="threads decoding and preparing images")
    warmup_runs: int = Field(3, ge=0, description="inference runs per session and batch size at start")

    # Execution provider and GPU batching (issue 16; docs/SERVICE.md "Execution providers")
    provider: Literal["cpu", "cuda", "tensorrt"] = Field(
        "cpu", description="onnxruntime execution provider; cuda and tensorrt need the gpu extra and fail at "
        "start when absent; a GPU provider changes the engine defaults to GPU_ENGINE_DEFAULTS")
    device_id: int = Field(0, ge=0, description="GPU ordinal for cuda / tensorrt")
    precision: Literal["fp32", "fp16"] = Field(
        "fp32", description="fp16: TensorRT fp16 engines, or the graph converted to fp16 (cuda, cpu)")
    io_binding: bool = Field(False, description="run batches through onnxruntime I/O binding")
    postprocess: Literal["worker", "pool"] = Field(
        "worker", description="where grasps are ranked: in the inference worker (CPU default) or on the "
        "decode_threads pool, so a GPU worker goes straight back to its next batch")
    trt_cache_dir: Path | None = Field(None, description="TensorRT engine and timing cache folder")

    @model_validator(mode="after")
    def _manifest_default_model(self) -> Settings:
        if self.default_model is None:
            try:
                self.default_model = manifest.default_alias(self.models_dir)
            except FileNotFoundError as e:
                raise ValueError(f"default_model is not set (GRASP_DEFAULT_MODEL) and {e}") from None
        return self

    @model_validator(mode="after")
    def _gpu_engine_defaults(self) -> Settings:
        if self.provider != "cpu":
            for name, value in GPU_ENGINE_DEFAULTS.items():
                if name not in self.model_fields_set:
                    setattr(self, name, value)
        return self

    # Interpreter (applied by service.__main__.main; see docs/SERVICE.md for the measurements)
    event_loop: Literal["uvloop", "asyncio"] = Field(
        "uvloop", description="event loop of both front ends: uvloop (faster) or the standard asyncio loop")
    gil_switch_interval_ms: float = Field(
        1.0, gt=0, description="how long a thread may hold the GIL while another waits (Python's default: 5); "
        "shorter lets the event loop answer, e.g. reject, while workers run numpy")

    # gRPC
    grpc_keepalive_time_ms: int = Field(20_000, gt=0)
    grpc_keepalive_timeout_ms: int = Field(10_000, gt=0)
    grpc_min_ping_interval_ms: int = Field(
        5_000, gt=0, description="clients may ping this often without being sent GOAWAY too_many_pings; "
        "half the 10 s of the most eager clients, so a timer firing early is no strike")

    # Connections: receipt deadlines and the descriptor budget (docs/SERVICE.md "Slow and idle clients")
    header_timeout_s: float = Field(
        10.0, gt=0, description="a connection must deliver a request's headers within this long of opening (or "
        "of the request's first byte on a kept-alive connection), else it is closed; also gRPC's handshake "
        "deadline (the HTTP/2 preface and SETTINGS)")
    body_timeout_s: float = Field(
        10.0, gt=0, description="a request body must arrive within this long of its headers, plus the time "
        "its bytes take at body_min_rate_bytes_s")
    body_min_rate_bytes_s: int = Field(
        64 * 1024, gt=0, description="slowest average upload rate a body may have after body_timeout_s")
    fd_reserve: int = Field(
        64, ge=16, description="descriptors kept back from every budget for model files, logs, pipes and probes")
    connection_budget: int | None = Field(
        None, ge=1, description="most HTTP connections held at once; None: the file limit less fd_reserve "
        "and grpc_max_connections. At the budget the oldest connection still sending its request is closed; "
        "when none is, a new one gets 503 with Retry-After")
    peer_connection_share: float = Field(
        0.5, gt=0, le=1, description="most of the HTTP budget one client address may hold (same rule as the "
        "budget, within that address); 1: no per-peer cap")
    peer_cap_exempt: list[str] = Field(
        default_factory=list, description="CIDRs the per-peer cap does not apply to: a NAT gateway or ingress "
        "that many clients share (e.g. [\"10.0.0.0/8\"])")
    grpc_max_connections: int = Field(
        128, ge=1, description="most gRPC connections held at once (gRPC closes newer ones at accept)")
    grpc_max_concurrent_rpcs: int = Field(
        256, ge=1, description="calls in progress at once; more get RESOURCE_EXHAUSTED")
    grpc_max_connection_idle_ms: int = Field(
        60_000, gt=0, description="a gRPC connection with no call in progress this long gets GOAWAY")
    grpc_stream_write_timeout_s: float = Field(
        10.0, gt=0, description="DetectStream: a client that reads no result this long is ended "
        "(DEADLINE_EXCEEDED)")

    # Shutdown
    shutdown_grace_s: float = Field(10.0, ge=0, description="SIGTERM: time to finish in-flight work")

    # Security: TLS, mutual TLS on gRPC, bearer tokens (all off by default; docs/SERVICE.md#security).
    tls_cert_file: Path | None = Field(
        None, description="PEM server certificate (chain first): HTTPS and gRPC over TLS; None: plaintext")
    tls_key_file: Path | None = Field(None, description="PEM private key of tls_cert_file")
    grpc_client_ca_file: Path | None = Field(
        None, description="mutual TLS on gRPC: refuse clients without a certificate signed by this PEM CA")
    access_tokens: SecretStr | None = Field(
        None, description="comma-separated bearer tokens; with these or access_tokens_file, /grasps* and "
        "every gRPC call but health need one (Authorization: Bearer <token>)")
    access_tokens_file: Path | None = Field(
        None, description="bearer tokens, one per line (# comments); re-read within a second of a change")

    @model_validator(mode="after")
    def _security_settings_agree(self) -> Settings:
        if (self.tls_cert_file is None) != (self.tls_key_file is None):
            raise ValueError("tls_cert_file and tls_key_file go together")
        if self.grpc_client_ca_file is not None and self.tls_cert_file is None:
            raise ValueError("grpc_client_ca_file (mutual TLS) needs tls_cert_file and tls_key_file")
        return self
