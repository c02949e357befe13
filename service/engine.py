"""The inference engine shared by HTTP and gRPC: onnxruntime sessions behind bounded micro-batch queues.

Per model, ``sessions`` worker threads each own one ``InferenceSession`` with
``intra_op_threads`` threads (spinning off, one inter-op thread).  A worker takes
the oldest queued job, waits at most ``max_wait_ms`` *from that job's enqueue
time* for up to ``max_batch`` jobs, drops jobs whose deadline has passed or
whose caller gave up, runs the batch and hands each row to the job's
``finish`` callback (post-processing runs in the worker, off the event loop).

Two ways to use the cores (docs/SERVICE.md has the measurements):
*parallel sessions* (``sessions`` = cores, 1 thread, ``max_batch`` 1) and
*batching* (1 session, ``intra_op_threads`` = cores, ``max_batch`` > 1).
``InferenceSession.run`` releases the GIL, so parallel sessions really run in parallel.

Where a model runs (``cpu``, ``cuda``, ``tensorrt``; fp32 or fp16) is the engine's
:class:`grasp.onnx_contract.Placement`; sessions are opened by
:func:`grasp.onnx_contract.open_session`, which states the fallback rules.  A provider
that is not there fails in :class:`Engine`'s constructor, before the service listens.
On a GPU every batch size up to ``max_batch`` is warmed up (each new shape costs a
kernel search there), and ``io_binding`` runs batches through
:class:`grasp.onnx_contract.BoundRunner`.

Admission is bounded: :meth:`Engine.admit` counts a request from before its body
is read until it is answered and refuses (QUEUE_FULL) beyond ``queue_size`` plus
what the sessions can hold, so a rejection costs microseconds and the queue never
grows without bound.  A *reserved* request (a gRPC stream's frame) is admitted past
that capacity: each stream holds one frame in work and the streams are capped
(``grpc_max_concurrent_rpcs``), so the excess is bounded, and a flood of one-off
requests is refused while the robot's stream keeps its frames.
"""

from __future__ import annotations

import collections
import contextlib
import logging
import math
import threading
import time
from collections.abc import Callable, Iterator
from concurrent.futures import Future
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import onnxruntime as ort

from grasp import manifest
from grasp.objdet_post import OBJDET_MODEL_NAME, DetectorInfo, detector_info
from grasp.onnx_contract import (
    CPU,
    INPUT_NAME,
    OUTPUT_NAMES,
    REQUIRED_METADATA,
    BoundRunner,
    Placement,
    check_available,
    open_session,
)
from service.errors import ErrorKind, ServiceError
from service.metrics import Metrics

log = logging.getLogger(__name__)

MODEL_SUFFIX = "grasp"  # "multigrasp" is also called "multi", and "multigrasp-avg" "multi-avg"
GRASP, DETECTOR = "grasp", "detector"  # ModelInfo.kind
DETECTOR_OBJECT_SCALE = 1.0  # reported for a detector that states no object scale (it sees letterboxed frames)
EWMA_WEIGHT = 0.1  # of the newest batch in the service-time estimate behind Retry-After
MIN_RETRY_AFTER_S = 1
ORT_DATATYPES = {"tensor(float)": "FP32", "tensor(float16)": "FP16", "tensor(uint8)": "UINT8",
                 "tensor(int64)": "INT64"}


@dataclass(frozen=True)
class TensorSpec:
    """One graph input or output in the Open Inference Protocol's terms (-1: dynamic)."""

    name: str
    datatype: str
    shape: list[int]


@dataclass(frozen=True)
class ModelInfo:
    """A model file and what its metadata says."""

    name: str
    version: str
    input_size: int
    object_scale: float
    path: Path
    metadata: dict[str, str]
    inputs: list[TensorSpec]
    outputs: list[TensorSpec]
    kind: str = GRASP  # or DETECTOR: an object detector (grasp.objdet_post layouts)
    detector: DetectorInfo | None = None

    @property
    def input_name(self) -> str:
        return self.detector.input_name if self.detector else INPUT_NAME

    @property
    def output_names(self) -> list[str]:
        return [o.name for o in self.outputs] if self.detector else list(OUTPUT_NAMES)

    @property
    def alias(self) -> str:
        """Short API name: "multigrasp" -> "multi", "multigrasp-avg" -> "multi-avg"."""
        base, sep, variant = self.name.partition("-")
        return (base.removesuffix(MODEL_SUFFIX) or base) + sep + variant


@dataclass(frozen=True)
class EngineConfig:
    """Thread, batch and queue settings of every model's runner."""

    sessions: int = 2
    intra_op_threads: int = 1
    max_batch: int = 1
    max_wait_ms: float = 0.0
    queue_size: int = 16
    warmup_runs: int = 3
    placement: Placement = CPU
    io_binding: bool = False


@dataclass(frozen=True)
class RunStats:
    """How one job was run: seconds queued (incl. batch wait), seconds in the session, batch size."""

    queue_s: float
    inference_s: float
    batch_size: int


@dataclass
class _Job:
    image: np.ndarray  # (S, S, 3) uint8 network input
    deadline: float  # time.monotonic()
    finish: Callable[[np.ndarray, np.ndarray, RunStats], Any]
    enqueued: float = field(default_factory=time.monotonic)
    future: Future = field(default_factory=Future)


def _specs(args: list) -> list[TensorSpec]:
    return [TensorSpec(a.name, ORT_DATATYPES.get(a.type, a.type),
                       [d if isinstance(d, int) else -1 for d in a.shape]) for a in args]


def _is_detector(meta: dict[str, str]) -> bool:
    """Our objdet export, or an Ultralytics YOLO export (``names`` metadata)."""
    return meta.get("model_name") == OBJDET_MODEL_NAME or "names" in meta


def read_model_info(path: Path) -> ModelInfo:
    """Open ``path`` once and check it against the ONNX model contract (grasp model or object detector)."""
    sess = open_session(path, CPU, intra_op_threads=1)  # metadata and shapes only
    meta = dict(sess.get_modelmeta().custom_metadata_map)
    inputs, outputs = _specs(sess.get_inputs()), _specs(sess.get_outputs())
    if _is_detector(meta):
        try:
            det = detector_info(meta, inputs[0].name, [d if d > 0 else None for d in inputs[0].shape],
                                [[d if d > 0 else None for d in o.shape] for o in outputs])
        except ValueError as e:
            raise ValueError(f"{path}: {e}") from None
        return ModelInfo(name=meta.get("model_name") or path.stem, version=meta.get("model_version", "unknown"),
                         input_size=det.input_size, object_scale=det.object_scale or DETECTOR_OBJECT_SCALE,
                         path=path, metadata=meta, inputs=inputs, outputs=outputs, kind=DETECTOR, detector=det)
    problems = []
    if [i.name for i in inputs] != [INPUT_NAME]:
        problems.append(f"inputs {[i.name for i in inputs]} are not [{INPUT_NAME!r}]")
    if not set(OUTPUT_NAMES) <= {o.name for o in outputs}:
        problems.append(f"outputs {[o.name for o in outputs]} lack {OUTPUT_NAMES}")
    for key in REQUIRED_METADATA:
        if key not in meta:
            problems.append(f"metadata lacks {key!r}")
    if problems:
        raise ValueError(f"{path} does not follow the ONNX model contract: " + "; ".join(problems))
    size = int(meta["input_size"])
    static = inputs[0].shape[2:]
    if any(d not in (-1, size) for d in static):
        raise ValueError(f"{path}: input shape {inputs[0].shape} disagrees with input_size {size}")
    return ModelInfo(name=meta["model_name"], version=meta.get("model_version", "unknown"), input_size=size,
                     object_scale=float(meta["object_scale"]), path=path, metadata=meta, inputs=inputs,
                     outputs=outputs)


def _manifest_models(models_dir: Path, onnx_files: list[Path]) -> list[ModelInfo]:
    """The files ``models_dir``'s manifest lists, each checked against its entry (alias, version)."""
    store = manifest.load(models_dir)  # refuses a manifest that names a missing file
    listed = {store.path(e) for e in store.entries}
    unlisted = [p.name for p in onnx_files if p not in listed]
    if unlisted:
        raise ValueError(f"{models_dir}: {', '.join(unlisted)} not in {manifest.MANIFEST_NAME} "
                         "(a model enters a store through grasp.manifest.ship)")
    infos = []
    for entry in store.entries:
        info = read_model_info(store.path(entry))
        if (info.alias, info.version) != (entry.alias, entry.version):
            raise ValueError(f"{info.path}: its metadata makes it {info.alias} version {info.version}, "
                             f"the manifest says {entry.alias} version {entry.version}")
        infos.append(info)
    return infos


def find_models(models_dir: Path) -> list[ModelInfo]:
    """The models of ``models_dir``: those its manifest lists, or, in a folder without one, every ``*.onnx``.

    Raises FileNotFoundError when there is none, ValueError when the manifest and the files disagree.
    """
    paths = sorted(Path(models_dir).glob("*.onnx"))
    if manifest.has_manifest(models_dir):
        infos = _manifest_models(Path(models_dir), paths)
    elif not paths:
        raise FileNotFoundError(f"no ONNX models (*.onnx) in {models_dir}")
    else:
        infos = [read_model_info(p) for p in paths]
    names = [i.name for i in infos]
    if len(set(names)) != len(names):
        raise ValueError(f"duplicate model_name in {models_dir}: {names}")
    return infos


def find_model(models_dir: Path, name: str) -> ModelInfo:
    """The model called ``name`` (its name or alias) among :func:`find_models`; KeyError when there is none."""
    infos = find_models(models_dir)
    for info in infos:
        if name in (info.name, info.alias):
            return info
    raise KeyError(f"no model {name!r} in {models_dir} (models: {', '.join(i.alias for i in infos)})")


class ModelRunner:
    """One model's bounded queue and its worker sessions."""

    def __init__(self, info: ModelInfo, config: EngineConfig, metrics: Metrics) -> None:
        self.info = info
        self.config = config
        self._metrics = metrics
        self._queue: collections.deque[_Job] = collections.deque()
        self._cond = threading.Condition()
        self._closed = False
        self._admitted = 0
        self._reserved = 0  # of which admitted past the capacity (admit(reserved=True))
        self._service_s = 0.0  # EWMA of seconds per batch
        self._threads: list[threading.Thread] = []
        # a model exported with a static batch of 1 (e.g. Ultralytics' default) runs one image at a time
        self.max_batch = 1 if info.inputs and info.inputs[0].shape[:1] == [1] else config.max_batch
        self.capacity = config.queue_size + config.sessions * self.max_batch
        self.session_providers: list[str] = []  # what onnxruntime built the sessions on (set by start)
        metrics.queue_depth.labels(info.name).set_function(lambda: len(self._queue))

    def start(self) -> None:
        """Open and warm up every session, then start the workers (blocking)."""
        placement = self.config.placement
        for i in range(self.config.sessions):
            sess = open_session(self.info.path, placement, self.config.intra_op_threads, self.max_batch,
                                self.info.input_size, input_name=self.info.input_name)
            self.session_providers = sess.get_providers()
            run = self._runner(sess)
            self._warm_up(run)
            t = threading.Thread(target=self._work, args=(run,), name=f"{self.info.alias}-session-{i}",
                                 daemon=True)
            t.start()
            self._threads.append(t)

    def _runner(self, sess: ort.InferenceSession) -> Callable[[np.ndarray], list[np.ndarray]]:
        """``x -> outputs`` through I/O binding or plain ``run`` (one per worker thread)."""
        if self.config.io_binding:
            return BoundRunner(sess, self.config.placement, self.info.input_name, self.info.output_names).run
        names, input_name = self.info.output_names, self.info.input_name
        return lambda x: sess.run(names, {input_name: x})

    def warmup_batches(self) -> list[int]:
        """Batch sizes run at start: 1 and ``max_batch``; on a GPU every size (each new shape costs a
        kernel search there, seconds at the first request otherwise)."""
        if self.config.placement.provider == "cpu":
            return sorted({1, self.max_batch})
        return list(range(1, self.max_batch + 1))

    def _warm_up(self, run: Callable[[np.ndarray], list[np.ndarray]]) -> None:
        size = self.info.input_size
        for batch in self.warmup_batches():
            x = np.zeros((batch, 3, size, size), np.float32)
            for _ in range(self.config.warmup_runs):
                run(x)

    @property
    def execution(self) -> dict[str, Any]:
        """Where this model runs: provider, device, precision, I/O binding, onnxruntime's provider list."""
        return {**self.config.placement.describe(), "io_binding": self.config.io_binding,
                "onnxruntime_providers": list(self.session_providers)}

    @contextlib.contextmanager
    def admit(self, reserved: bool = False) -> Iterator[None]:
        """Count one request in the pipeline; QUEUE_FULL when ``capacity`` are already in, unless ``reserved``."""
        with self._cond:
            if self._admitted >= self.capacity and not reserved:
                raise ServiceError(ErrorKind.QUEUE_FULL,
                                   f"model {self.info.alias!r} is at capacity ({self.capacity} requests "
                                   "in progress); retry later", retry_after_s=self.retry_after_s())
            self._admitted += 1
            self._reserved += reserved
        try:
            yield
        finally:
            with self._cond:
                self._admitted -= 1
                self._reserved -= reserved

    @property
    def admitted(self) -> int:
        """Requests admitted and not yet answered."""
        return self._admitted

    def retry_after_s(self) -> int:
        """Seconds until the queue has likely drained (at least 1)."""
        batches = len(self._queue) / max(self.max_batch, 1)
        return max(MIN_RETRY_AFTER_S, math.ceil(batches * self._service_s / self.config.sessions))

    def submit(self, image: np.ndarray, deadline: float,
               finish: Callable[[np.ndarray, np.ndarray, RunStats], Any]) -> Future:
        """Queue one network input (S, S, 3) uint8.

        The future gets ``finish(rects (K, 5), scores (K,), stats)``, called in the worker (for a
        detector, ``finish(*outputs_row, stats)``: ``boxes, scores`` or the Ultralytics output).
        """
        job = _Job(image, deadline, finish)
        with self._cond:
            if self._closed:
                raise ServiceError(ErrorKind.NOT_READY, "the engine is shut down")
            if len(self._queue) >= self.capacity + self._reserved:
                raise ServiceError(ErrorKind.QUEUE_FULL, f"queue of {self.info.alias!r} is full",
                                   retry_after_s=self.retry_after_s())
            self._queue.append(job)
            self._cond.notify()
        return job.future

    def _take_batch(self) -> list[_Job] | None:
        """Block until a batch is due: ``max_batch`` jobs queued, or ``max_wait`` after the oldest."""
        max_wait = self.config.max_wait_ms / 1000
        with self._cond:
            while not self._closed:
                if not self._queue:
                    self._cond.wait()
                    continue
                due = self._queue[0].enqueued + max_wait - time.monotonic()
                if len(self._queue) >= self.max_batch or due <= 0:
                    n = min(self.max_batch, len(self._queue))
                    return [self._queue.popleft() for _ in range(n)]
                self._cond.wait(due)
            return None

    def _live(self, batch: list[_Job]) -> list[_Job]:
        """Drop jobs whose caller gave up or whose deadline passed, before any compute."""
        now = time.monotonic()
        live = []
        for job in batch:
            if not job.future.set_running_or_notify_cancel():
                continue
            if job.deadline <= now:  # the front end counts the rejection when it answers
                job.future.set_exception(ServiceError(
                    ErrorKind.DEADLINE_EXCEEDED,
                    f"deadline passed after {1000 * (now - job.enqueued):.1f} ms in the queue; not computed"))
                continue
            live.append(job)
        return live

    def _work(self, run: Callable[[np.ndarray], list[np.ndarray]]) -> None:
        model = self.info.name
        size = self.info.input_size
        # The worker's input buffer, allocated once: each image is copied into it as CHW float32 in one
        # pass (measured: 2.3 ms for a batch of 32 where casting the stacked, transposed batch took 51).
        inputs = np.empty((self.max_batch, 3, size, size), np.float32)
        scale = self.info.detector.input_scale if self.info.detector is not None else 1.0
        while (batch := self._take_batch()) is not None:
            live = self._live(batch)
            if not live:
                continue
            started = time.monotonic()
            try:
                x = inputs[:len(live)]  # (B, 3, S, S), contiguous
                for i, job in enumerate(live):
                    np.copyto(x[i], job.image.transpose(2, 0, 1))
                if scale != 1.0:
                    x *= np.float32(scale)
                outs = run(x)
            except Exception as e:  # onnxruntime raises its own exception types
                log.exception("inference failed on %s", model)
                for job in live:
                    job.future.set_exception(ServiceError(ErrorKind.INTERNAL, f"inference failed: {e}"))
                continue
            done = time.monotonic()
            self._service_s += EWMA_WEIGHT * ((done - started) - self._service_s)
            self._metrics.batch_size.labels(model).observe(len(live))
            self._metrics.stage_seconds.labels("inference", model).observe(done - started)
            for i, job in enumerate(live):
                stats = RunStats(started - job.enqueued, done - started, len(live))
                self._metrics.stage_seconds.labels("queue", model).observe(stats.queue_s)
                try:
                    job.future.set_result(job.finish(*(o[i] for o in outs), stats))
                except Exception as e:  # the caller's callback: hand its error to the caller
                    job.future.set_exception(e)

    def close(self) -> None:
        """Stop the workers; queued jobs fail with NOT_READY."""
        with self._cond:
            self._closed = True
            pending = list(self._queue)
            self._queue.clear()
            self._cond.notify_all()
        for job in pending:
            if job.future.set_running_or_notify_cancel():
                job.future.set_exception(ServiceError(ErrorKind.NOT_READY, "the engine is shutting down"))
        for t in self._threads:
            t.join()


class Engine:
    """Every loaded model's runner."""

    def __init__(self, infos: list[ModelInfo], config: EngineConfig, metrics: Metrics) -> None:
        check_available(config.placement)  # a missing provider fails here, before the service listens
        self.config = config
        self.runners = {i.name: ModelRunner(i, config, metrics) for i in infos}
        for info in infos:
            metrics.model_info.labels(info.name).info({
                "version": info.version, "input_size": str(info.input_size),
                "object_scale": str(info.object_scale), "file": info.path.name,
                **config.placement.describe()})

    @property
    def models(self) -> dict[str, ModelInfo]:
        return {name: r.info for name, r in self.runners.items()}

    @property
    def grasp_models(self) -> dict[str, ModelInfo]:
        return {name: i for name, i in self.models.items() if i.kind == GRASP}

    @property
    def detectors(self) -> dict[str, ModelInfo]:
        """Loaded object detectors (sorted by name; the first serves ``?object=``)."""
        return {name: i for name, i in sorted(self.models.items()) if i.kind == DETECTOR}

    def start(self) -> None:
        """Load, warm up and start every model (blocking: call it off the event loop)."""
        for runner in self.runners.values():
            t0 = time.monotonic()
            runner.start()
            ex = runner.execution
            log.info("loaded model %s (%s) version %s from %s on provider %s, device %s, precision %s "
                     "(onnxruntime providers %s, I/O binding %s): %d session(s) x %d thread(s), max batch %d, "
                     "max wait %.1f ms, warm in %.2f s", runner.info.name, runner.info.alias, runner.info.version,
                     runner.info.path, ex["provider"], ex["device"], ex["precision"], ex["onnxruntime_providers"],
                     "on" if ex["io_binding"] else "off", self.config.sessions, self.config.intra_op_threads,
                     runner.max_batch, self.config.max_wait_ms, time.monotonic() - t0)

    def runner(self, name: str) -> ModelRunner:
        """The runner of ``name`` ("multigrasp" or its alias "multi"); INVALID_ARGUMENT when unknown."""
        for runner in self.runners.values():
            if name in (runner.info.name, runner.info.alias):
                return runner
        known = sorted(r.info.alias for r in self.runners.values())
        raise ServiceError(ErrorKind.INVALID_ARGUMENT, f"unknown model {name!r}; loaded: {known}")

    def close(self) -> None:
        for runner in self.runners.values():
            runner.close()
