"""Prometheus metrics of one service instance (its own registry, served at ``/metrics``).

Names carry base units (``_seconds``) and counters end in ``_total``.  Latency
buckets are fine below 50 ms, where a real-time service lives.  No ``*_created``
series: prometheus_client's creation timestamps would double the series count for
nothing (Prometheus does not use them), so :class:`Metrics` turns them off.
"""

from __future__ import annotations

from enum import StrEnum

from prometheus_client import CollectorRegistry, Counter, Gauge, Histogram, Info, disable_created_metrics

from service.errors import ErrorKind

LATENCY_BUCKETS_S = (0.001, 0.0025, 0.005, 0.0075, 0.01, 0.0125, 0.015, 0.02, 0.025, 0.03, 0.04, 0.05,
                     0.075, 0.1, 0.15, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0)
BATCH_BUCKETS = (1, 2, 3, 4, 6, 8, 12, 16, 24, 32)
STAGES = ("decode", "queue", "inference", "postprocess")
STREAM_OUTCOMES = ("received", "processed", "dropped")
REJECTION_REASONS = tuple(k.value for k in ErrorKind if k is not ErrorKind.INTERNAL)


class CloseReason(StrEnum):
    """Why the service closed an HTTP connection itself (``service.connections``); the ``reason`` label of
    ``grasp_connections_closed_total``."""

    HEADER_TIMEOUT = "header_timeout"
    BODY_TIMEOUT = "body_timeout"
    SHED = "shed"  # still receiving at the budget: closed to make room for a new connection
    OVER_BUDGET = "over_budget"  # new, at the budget, none to shed: refused with 503
    PEER_CAP = "peer_cap"  # new, its address at its cap, none of its own to shed: refused with 503


# gRPC closes slow and surplus connections in its core, uncounted; what the service ends itself is a
# DetectStream whose client stopped reading.
GRPC_STALLED_READER = "stalled_reader"


class Metrics:
    """All service metrics, registered in ``self.registry``."""

    def __init__(self) -> None:
        # prometheus_client has no per-registry switch: this is process-wide (the service owns its process).
        disable_created_metrics()
        r = self.registry = CollectorRegistry()
        self.request_seconds = Histogram(
            "grasp_request_duration_seconds", "Request latency by protocol, route and status",
            ["protocol", "route", "status"], buckets=LATENCY_BUCKETS_S, registry=r)
        self.stage_seconds = Histogram(
            "grasp_stage_duration_seconds", "Time per request spent in each stage",
            ["stage", "model"], buckets=LATENCY_BUCKETS_S, registry=r)
        self.batch_size = Histogram(
            "grasp_batch_size", "Images per onnxruntime run", ["model"], buckets=BATCH_BUCKETS, registry=r)
        self.queue_depth = Gauge(
            "grasp_queue_depth", "Requests waiting for an inference session", ["model"], registry=r)
        self.in_flight = Gauge(
            "grasp_in_flight_requests", "Admitted requests not yet answered", registry=r)
        self.rejections = Counter(
            "grasp_rejections_total", "Requests refused, by reason", ["reason"], registry=r)
        self.stream_frames = Counter(
            "grasp_stream_frames_total", "DetectStream frames by outcome (received, processed, dropped)",
            ["outcome"], registry=r)
        self.ready = Gauge("grasp_ready", "1 when the models are loaded and warm and not draining",
                           registry=r)
        self.object_requests = Counter(
            "grasp_object_requests_total", "Object-conditioned requests by object and whether it was found",
            ["object", "found"], registry=r)
        self.connections_closed = Counter(
            "grasp_connections_closed_total", "Connections the service closed itself, by protocol and reason "
            "(missed a receipt deadline, shed at the budget, refused over it)", ["protocol", "reason"], registry=r)
        self.open_connections = Gauge(
            "grasp_open_connections", "Connections open now, by protocol", ["protocol"], registry=r)
        self.connection_budget = Gauge(
            "grasp_connection_budget", "Most connections held at once, by protocol", ["protocol"], registry=r)
        self.model_info = Info("grasp_model", "Loaded models", ["model"], registry=r)
        # Create the label sets known up front, so rate() sees the first increment after a restart.
        for outcome in STREAM_OUTCOMES:
            self.stream_frames.labels(outcome=outcome)
        for reason in REJECTION_REASONS:
            self.rejections.labels(reason=reason)
        for reason in CloseReason:
            self.connections_closed.labels(protocol="http", reason=reason.value)
        self.connections_closed.labels(protocol="grpc", reason=GRPC_STALLED_READER)
