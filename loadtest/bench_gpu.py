"""GPU benchmark of the grasp service (issue 16): one prepared script, well under 10 minutes; not a test.

On one host, in one run, it measures and writes a JSON report and a PNG plot beside it:

1. **network throughput vs batch size** (no service): images/s of the ONNX model per placement
   (e.g. ``tensorrt:fp16``, ``cuda:fp32``, ``cpu:fp32``), the first one also through I/O binding;
2. **fp16 parity** with fp32 on the object-wise validation split of the Cornell crops
   (:mod:`grasp.evaluation.parity`: raw outputs, top-1 agreement, accuracy of both);
3. **the service end to end** (``python -m service`` on loopback, 640x480 JPEG frames), once on
   the GPU provider and once on the CPU provider *on the same host*:
   a. 1, 8 and 32 concurrent gRPC ``DetectStream`` streams at 40 FPS each, open loop: per-frame
      latency from its intended send time (p50/p99 pooled and the worst stream's p99), drops;
   b. gRPC and HTTP closed loop at ``--concurrency`` clients: throughput and latency;
   c. the same closed loops over ``--replicas`` service processes sharing the GPU, the clients
      spread over them: one Python process holds the GIL for its HTTP/gRPC handling, decoding
      glue and ranking, so host-side work scales across cores with processes;
   and for every phase where the server's time went (its ``grasp_stage_duration_seconds``:
   decode, queue, inference, postprocess; mean batch size).

``--provider auto`` (the default) takes TensorRT when onnxruntime can build a session on it (its
libraries are installed), else CUDA, and says which in the report.

Load comes from ``--client-procs`` processes (one Python process cannot offer thousands of requests per
second); HTTP goes through ``rawhttp``.  Each phase is skipped, and says so, when it would end past
``--budget-s``.  ``--quick`` runs the same code on the CPU in about a minute (the "GPU" side is then the
CPU provider in the GPU batching mode): a check that the script works, never a GPU figure.

Usage, on a host with ``onnxruntime-gpu`` (docs/BENCHMARKS.md)::

    PYTHONPATH=. python loadtest/bench_gpu.py --out results/bench/bench-gpu.json
    PYTHONPATH=. nice -n 19 python loadtest/bench_gpu.py --quick --out runs/bench/gpu-quick.json
"""

from __future__ import annotations

import argparse
import asyncio
import json
import multiprocessing
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import grpc
import httpx
import numpy as np
import rawhttp
from bench import CORNELL, FRAME_H, FRAME_W, JPEG, REPO, Server, camera_frames, cpu_cost, cpu_seconds, percentiles
from load import OK, Recorder, Request, StreamTotals, arrival_offsets, grpc_closed, machine, stream_open
from prometheus_client.parser import text_string_to_metric_families

from grasp.evaluation.parity import parity, validation_images
from grasp.onnx_contract import (
    INPUT_NAME,
    PROVIDERS,
    BoundRunner,
    Placement,
    ProviderError,
    available_providers,
    open_session,
)
from grasp_rpc.v1 import grasp_pb2_grpc

MS = 1000.0
MODEL = "multi"
TOP_K = 5
WARMUP_RUNS = 3
STAGES = ("decode", "queue", "inference", "postprocess")
TARGET_GRPC_IMG_S = 2000.0  # issue 16, on one H100
TARGET_STREAM_P99_MS = 15.0  # for each of 32 concurrent 40 FPS streams
SERVER_START_ESTIMATE_S = 30.0  # per service process
PAUSE_S = 0.5
PLOT_DPI = 110


@dataclass(frozen=True)
class Plan:
    """What one run measures, and for how long."""

    provider: str
    precision: str
    device_id: int
    net_placements: list[tuple[str, str]]
    batches: list[int]
    net_seconds: float
    parity_limit: int
    stream_counts: list[int]
    fps: float
    concurrency: list[int]
    seconds: float
    warmup: float
    client_procs: int
    replicas: int
    sides: dict[str, dict[str, str]]  # service side -> GRASP_* environment
    budget_s: float
    quick: bool


def gpu_env(provider: str, precision: str, device_id: int, trt_cache: Path, quick: bool) -> dict[str, str]:
    """The GPU side's service settings: the provider, its GPU engine defaults, I/O binding on."""
    env = {"GRASP_PROVIDER": provider, "GRASP_PRECISION": precision, "GRASP_DEVICE_ID": str(device_id),
           "GRASP_IO_BINDING": "true", "GRASP_TRT_CACHE_DIR": str(trt_cache), "GRASP_WARMUP_RUNS": "2"}
    if quick:  # the CPU provider in the GPU batching mode (a CPU provider keeps the CPU defaults otherwise)
        env.update(GRASP_SESSIONS="1", GRASP_INTRA_OP_THREADS=str(os.cpu_count() or 1), GRASP_MAX_BATCH="8",
                   GRASP_MAX_WAIT_MS="2", GRASP_QUEUE_SIZE="64", GRASP_POSTPROCESS="pool",
                   GRASP_WARMUP_RUNS="1")
    return env


def pick_provider(wanted: str, model: Path, device_id: int, precision: str, trt_cache: Path,
                  max_batch: int) -> tuple[str, str]:
    """``auto``: TensorRT when onnxruntime can build a session on it, else CUDA; the choice and why.

    The probe builds the engine the network phase then loads from ``trt_cache`` (same profile)."""
    if wanted != "auto":
        return wanted, "asked for"
    try:
        open_session(model, Placement("tensorrt", device_id, precision, trt_cache), max_batch=max_batch,
                     input_size=224)
        return "tensorrt", "auto: a TensorRT session could be built"
    except (ProviderError, RuntimeError) as e:  # onnxruntime's own errors are RuntimeErrors
        return "cuda", f"auto: TensorRT unusable ({e})"


def make_plan(a: argparse.Namespace, provider: str, trt_cache: Path) -> Plan:
    if a.quick:
        precision = a.precision
        net = [("cpu", "fp32"), ("cpu", "fp16")]
        batches, net_s, parity_limit = [1, 8], 0.5, 16
        streams, conc, seconds, warmup, procs, replicas = [1, 2], [4], 2.0, 0.5, 1, 1
    else:
        precision = a.precision
        net = [(provider, precision), ("cuda", "fp32"), ("cpu", "fp32")]
        batches, net_s, parity_limit = a.batches, a.net_seconds, a.parity_limit
        streams, conc, seconds, warmup, procs = a.streams, a.concurrency, a.seconds, a.warmup, a.client_procs
        replicas = a.replicas
    net = list(dict.fromkeys(net))
    cpu_side = {"GRASP_PROVIDER": "cpu", "GRASP_WARMUP_RUNS": "1" if a.quick else "2"}
    sides = {"gpu" if not a.quick else "batching-mode-on-cpu": gpu_env(provider, precision, a.device_id, trt_cache,
                                                                        a.quick)}
    if not a.skip_cpu_service:
        sides["cpu"] = cpu_side
    return Plan(provider, precision, a.device_id, net, batches, net_s, parity_limit, streams, a.fps, conc, seconds,
                warmup, procs, replicas, sides, a.budget_s, a.quick)


class Clock:
    """The run's time budget: a phase that would end past it is skipped."""

    def __init__(self, budget_s: float) -> None:
        self.t0, self.budget_s = time.monotonic(), budget_s
        self.skipped: list[str] = []

    @property
    def elapsed(self) -> float:
        return time.monotonic() - self.t0

    def allows(self, what: str, estimate_s: float) -> bool:
        if self.elapsed + estimate_s <= self.budget_s:
            return True
        self.skipped.append(f"{what} (needs ~{estimate_s:.0f} s at {self.elapsed:.0f} s of {self.budget_s:.0f})")
        print(f"skipped: {self.skipped[-1]}", flush=True)
        return False


# ------------------------------------------------------------------ 1. network throughput vs batch size


def net_throughput(model: Path, placement: Placement, batches: list[int], seconds: float, io_binding: bool,
                   size: int) -> dict:
    """Images/s and ms per batch of the bare network at each batch size (random images, fp32 input)."""
    t0 = time.monotonic()
    sess = open_session(model, placement, max_batch=max(batches), input_size=size)
    opened_s = time.monotonic() - t0
    names = [o.name for o in sess.get_outputs()]
    run = (BoundRunner(sess, placement, INPUT_NAME, names).run if io_binding
           else lambda x: sess.run(names, {INPUT_NAME: x}))
    rng = np.random.default_rng(0)
    rows = []
    for batch in batches:
        x = rng.integers(0, 256, (batch, 3, size, size)).astype(np.float32)
        for _ in range(WARMUP_RUNS):
            run(x)
        times = []
        end = time.perf_counter() + seconds
        while time.perf_counter() < end or len(times) < 3:
            t = time.perf_counter()
            run(x)
            times.append(time.perf_counter() - t)
        rows.append({"batch": batch, "runs": len(times), "images_per_s": round(batch * len(times) / sum(times), 1),
                     "ms_per_batch_p50": round(float(np.median(times)) * MS, 3)})
        print(f"  {placement.provider}:{placement.precision}{' io-binding' if io_binding else ''} batch {batch:>4}: "
              f"{rows[-1]['images_per_s']:>9.1f} img/s, {rows[-1]['ms_per_batch_p50']} ms/batch", flush=True)
    return {**placement.describe(), "io_binding": io_binding, "onnxruntime_providers": sess.get_providers(),
            "session_open_s": round(opened_s, 2), "by_batch": rows}


# ------------------------------------------------------------------ 3. load, from several client processes


def _spread(total: int, procs: int) -> list[int]:
    """``total`` clients or streams over at most ``procs`` processes (none empty)."""
    procs = max(1, min(procs, total))
    return [total // procs + (1 if i < total % procs else 0) for i in range(procs)]


async def _streams(target: str, frames: list[bytes], first: int, n: int, total: int, fps: float, warmup: float,
                   duration: float) -> list[tuple[Recorder, StreamTotals]]:
    """Streams ``first .. first+n-1`` of ``total``, each at ``fps`` in open loop with its own recorder; their
    frames are spread evenly over the frame interval (unsynchronised cameras)."""
    req = Request(MODEL, TOP_K, None)
    async with grpc.aio.insecure_channel(target) as channel:
        stub = grasp_pb2_grpc.GraspDetectorStub(channel)
        await channel.channel_ready()
        start = time.perf_counter() + 0.2
        out = [(Recorder(start + warmup), StreamTotals()) for _ in range(n)]
        offsets = arrival_offsets(fps, warmup + duration, poisson=False)
        await asyncio.gather(*(stream_open(stub, req, frames, first + i, offsets + (first + i) / (fps * total), start,
                                           rec, totals) for i, (rec, totals) in enumerate(out)))
    return out


def _streams_worker(job: tuple) -> list[tuple[Recorder, StreamTotals]]:
    return asyncio.run(_streams(*job))


async def _http_closed(url: str, frames: list[bytes], concurrency: int, warmup: float, duration: float) -> Recorder:
    """``concurrency`` rawhttp clients posting their next frame when the last one is answered."""
    client = rawhttp.Client(url, concurrency)
    start = time.perf_counter()
    rec, end = Recorder(start + warmup), start + warmup + duration

    async def worker(k: int) -> None:
        i = k
        while (now := time.perf_counter()) < end:
            try:
                r = await client.post(f"/grasps?model={MODEL}&top_k={TOP_K}", frames[i % len(frames)], JPEG)
                outcome = OK if r.status == 200 else f"http_{r.status}"
            except (OSError, TimeoutError, rawhttp.ProtocolError) as e:
                outcome = type(e).__name__
            rec.record(now, now, time.perf_counter(), outcome)
            i += concurrency

    try:
        await asyncio.gather(*(worker(k) for k in range(concurrency)))
    finally:
        await client.aclose()
    return rec


def _closed_worker(job: tuple) -> Recorder:
    protocol, where, frames, concurrency, warmup, duration = job
    if protocol == "http":
        return asyncio.run(_http_closed(where, frames, concurrency, warmup, duration))
    rec, _ = asyncio.run(grpc_closed(where, Request(MODEL, TOP_K, None), frames, concurrency, warmup, duration))
    return rec


def _pool(procs: int):
    return multiprocessing.get_context("spawn").Pool(procs)


def stage_totals(url: str) -> dict[str, tuple[float, float]]:
    """Server histograms of the grasp model: stage -> (sum s, count), and ``batch`` -> (images, runs)."""
    text = httpx.get(f"{url}/metrics", timeout=30).text
    out: dict[str, list[float]] = {}
    for family in text_string_to_metric_families(text):
        for s in family.samples:
            if s.labels.get("model") != "multigrasp":
                continue
            if family.name == "grasp_stage_duration_seconds" and s.name.endswith(("_sum", "_count")):
                out.setdefault(s.labels["stage"], [0.0, 0.0])[s.name.endswith("_count")] = s.value
            elif family.name == "grasp_batch_size" and s.name.endswith(("_sum", "_count")):
                out.setdefault("batch", [0.0, 0.0])[s.name.endswith("_count")] = s.value
    return {k: (v[0], v[1]) for k, v in out.items()}


def stage_breakdown(before: dict, after: dict) -> dict[str, float | None]:
    """Mean ms in each server stage between two scrapes (per request; ``inference`` per batch run, which
    every request of the batch waits for), and the mean batch size."""
    out: dict[str, float | None] = {}
    for stage in STAGES:
        s0, c0 = before.get(stage, (0.0, 0.0))
        s1, c1 = after.get(stage, (0.0, 0.0))
        out[f"{stage}_ms"] = round((s1 - s0) / (c1 - c0) * MS, 3) if c1 > c0 else None
    i0, r0 = before.get("batch", (0.0, 0.0))
    i1, r1 = after.get("batch", (0.0, 0.0))
    out["mean_batch"] = round((i1 - i0) / (r1 - r0), 2) if r1 > r0 else None
    return out


def _cpu_seconds(servers: list[Server]) -> float:
    return sum(cpu_seconds(sv.proc.pid) for sv in servers)


def _stage_totals(servers: list[Server]) -> dict[str, tuple[float, float]]:
    out: dict[str, tuple[float, float]] = {}
    for sv in servers:
        for k, (a, b) in stage_totals(sv.url).items():
            s0, c0 = out.get(k, (0.0, 0.0))
            out[k] = (s0 + a, c0 + b)
    return out


@dataclass
class Side:
    """Running service processes (one, or replicas on the same host) and what was measured on them."""

    name: str
    servers: list[Server]
    results: dict = field(default_factory=dict)

    def phase(self, label: str, fn, *args) -> dict:
        before, cpu0 = _stage_totals(self.servers), _cpu_seconds(self.servers)
        result = fn(*args)
        answered = result.get("answered") or 0
        result["server_cpu"] = cpu_cost(_cpu_seconds(self.servers) - cpu0, answered)
        result["server_stages"] = stage_breakdown(before, _stage_totals(self.servers))
        self.results[label] = result
        time.sleep(PAUSE_S)
        return result


def streams_phase(target: str, frames: list[bytes], n: int, plan: Plan) -> dict:
    jobs, first = [], 0
    for k in _spread(n, plan.client_procs):
        jobs.append((target, frames, first, k, n, plan.fps, plan.warmup, plan.seconds))
        first += k
    with _pool(len(jobs)) as pool:
        per_stream = [s for part in pool.map(_streams_worker, jobs) for s in part]
    p99s = [percentiles(rec.latencies).get("p99_ms") for rec, _ in per_stream]
    lat = [t for rec, _ in per_stream for t in rec.latencies]
    sent = sum(t.sent for _, t in per_stream)
    dropped = sum(t.dropped for _, t in per_stream)
    errors = sum(sum(v for k, v in rec.outcomes.items() if k != OK) for rec, _ in per_stream)
    answered = sum(t.answered for _, t in per_stream)
    worst = max((p for p in p99s if p is not None), default=None)
    out = {"streams": n, "fps_per_stream": plan.fps, "seconds": plan.seconds, "frames_sent": sent,
           "answered": answered, "dropped": dropped, "errors": errors,
           "latency_from_intended_send": percentiles(lat), "worst_stream_p99_ms": worst,
           "stream_p99_ms": p99s}
    print(f"    {n:>3} streams x {plan.fps:g} FPS: p50 {out['latency_from_intended_send'].get('p50_ms')} "
          f"p99 {out['latency_from_intended_send'].get('p99_ms')} ms, worst stream p99 {worst} ms, "
          f"dropped {dropped}/{sent}, errors {errors}", flush=True)
    return out


def closed_phase(protocol: str, where: list[str], frames: list[bytes], concurrency: int, plan: Plan) -> dict:
    """Closed loop over the client processes, process ``j`` on target ``j mod len(where)``."""
    procs = max(plan.client_procs, len(where))
    jobs = [(protocol, where[j % len(where)], frames, k, plan.warmup, plan.seconds)
            for j, k in enumerate(_spread(concurrency, procs))]
    with _pool(len(jobs)) as pool:
        recs = pool.map(_closed_worker, jobs)
    lat = [t for r in recs for t in r.latencies]
    outcomes: dict[str, int] = {}
    for r in recs:
        for k, v in r.outcomes.items():
            outcomes[k] = outcomes.get(k, 0) + v
    out = {"protocol": protocol, "concurrency": concurrency, "client_procs": len(jobs), "replicas": len(where),
           "seconds": plan.seconds,
           "throughput_per_s": round(sum(r.answered_per_s(plan.seconds) for r in recs), 1),
           "answered": outcomes.get(OK, 0), "outcomes": outcomes, "latency": percentiles(lat)}
    print(f"    {protocol} closed c={concurrency:>3} x{len(where)}: {out['throughput_per_s']:>8.1f} img/s, p50 "
          f"{out['latency'].get('p50_ms')} p99 {out['latency'].get('p99_ms')} ms, outcomes {outcomes}", flush=True)
    return out


def service_side(name: str, env: dict[str, str], models_dir: Path, frames: list[bytes], plan: Plan,
                 clock: Clock, replicas: int = 1) -> dict:
    """One service (or ``replicas`` of it): the stream runs (a single service only), then the closed loops."""
    phase_s = plan.warmup + plan.seconds + 2 * PAUSE_S + 2
    if not clock.allows(f"{name} service start", SERVER_START_ESTIMATE_S * replicas):
        return {"skipped": "time budget"}
    t0 = time.monotonic()
    servers: list[Server] = []
    try:
        for _ in range(replicas):  # one after the other: the first fills the TensorRT engine cache
            servers.append(Server(models_dir, {**env, "GRASP_DEFAULT_MODEL": MODEL}))
        side = Side(name, servers)
        meta = httpx.get(f"{servers[0].url}/v2/models/{MODEL}", timeout=30).json()
        info = {"env": env, "replicas": replicas, "start_s": round(time.monotonic() - t0, 1),
                "execution": meta.get("execution"), "model_version": meta["versions"][0]}
        print(f"  [{name}] {replicas} service process(es) up in {info['start_s']} s: {info['execution']}", flush=True)
        if replicas == 1:
            for n in plan.stream_counts:
                if clock.allows(f"{name} {n} streams", phase_s):
                    side.phase(f"grpc_streams_{n}", streams_phase, servers[0].grpc_target, frames, n, plan)
        for protocol in ("grpc", "http"):
            where = [sv.grpc_target if protocol == "grpc" else sv.url for sv in servers]
            for c in plan.concurrency:
                if clock.allows(f"{name} {protocol} closed c={c}", phase_s):
                    side.phase(f"{protocol}_closed_{c}", closed_phase, protocol, where, frames, c, plan)
    finally:
        for sv in servers:
            sv.stop()
    return {**info, "phases": side.results}


# ------------------------------------------------------------------ report, plot, main


def gpu_name() -> str | None:
    """The GPU(s) nvidia-smi names, or None without one."""
    if not shutil.which("nvidia-smi"):
        return None
    out = subprocess.run(["nvidia-smi", "--query-gpu=name,driver_version,memory.total", "--format=csv,noheader"],
                         capture_output=True, text=True, timeout=30, check=False)
    return out.stdout.strip() or None


def targets(report: dict) -> dict:
    """The issue's targets against what the GPU side measured (None where it was not measured)."""
    gpu_sides = [s.get("phases", {}) for name, s in report["service"].items() if name.startswith("gpu")]
    grpc_best = max((p["throughput_per_s"] for ph in gpu_sides for k, p in ph.items() if k.startswith("grpc_closed")),
                    default=None)
    s32 = report["service"].get("gpu", {}).get("phases", {}).get("grpc_streams_32", {}).get("worst_stream_p99_ms")
    acc = (report.get("parity") or {}).get("accuracy", {})
    delta = acc.get("top1_delta_points")
    return {"grpc_img_per_s": grpc_best, "grpc_img_per_s_target": TARGET_GRPC_IMG_S,
            "grpc_met": None if grpc_best is None else grpc_best >= TARGET_GRPC_IMG_S,
            "streams_32_worst_p99_ms": s32, "streams_32_p99_target_ms": TARGET_STREAM_P99_MS,
            "streams_met": None if s32 is None else s32 <= TARGET_STREAM_P99_MS,
            "fp16_top1_delta_points": delta, "fp16_met": None if delta is None else abs(delta) <= 0.5}


def plot(report: dict, path: Path) -> None:
    """Four panels: network img/s vs batch; stream latency vs streams; e2e img/s vs concurrency; server stages."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(2, 2, figsize=(12, 8.5))
    for net in report["network"]:
        rows = net["by_batch"]
        label = f"{net['provider']}:{net['precision']}{' io-binding' if net['io_binding'] else ''}"
        ax[0, 0].plot([r["batch"] for r in rows], [r["images_per_s"] for r in rows], marker="o", label=label)
    ax[0, 0].set(xscale="log", yscale="log", xlabel="batch size", ylabel="images / s", title="network only")
    colours = {}
    for name, side in report["service"].items():
        phases = side.get("phases", {})
        colour = colours.setdefault(name, f"C{len(colours)}")
        streams = sorted((p for k, p in phases.items() if k.startswith("grpc_streams")), key=lambda p: p["streams"])
        if streams:
            x = [p["streams"] for p in streams]
            ax[0, 1].plot(x, [p["latency_from_intended_send"].get("p50_ms") for p in streams], ":", marker="o",
                          color=colour, label=f"{name} p50")
            ax[0, 1].plot(x, [p["worst_stream_p99_ms"] for p in streams], "-", marker="o", color=colour,
                          label=f"{name} worst-stream p99")
        for protocol, style in (("grpc", "-"), ("http", "--")):
            runs = sorted((p for k, p in phases.items() if k.startswith(f"{protocol}_closed")),
                          key=lambda p: p["concurrency"])
            if runs:
                ax[1, 0].plot([p["concurrency"] for p in runs], [p["throughput_per_s"] for p in runs], style,
                              marker="o", color=colour, label=f"{name} {protocol}")
    fps = report["plan"]["fps"]
    ax[0, 1].axhline(TARGET_STREAM_P99_MS, color="grey", lw=0.8, label=f"target p99 {TARGET_STREAM_P99_MS:g} ms")
    ax[0, 1].set(xlabel=f"concurrent gRPC streams at {fps:g} FPS", ylabel="ms from intended send", yscale="log",
                 title="streams, 640x480 JPEG")
    ax[1, 0].set(xlabel="concurrent clients (closed loop)", ylabel="images / s", title="end to end, 640x480 JPEG")
    names = [n for n, s in report["service"].items() if s.get("phases")]
    width = 0.8 / max(len(names), 1)
    for i, name in enumerate(names):
        phases = report["service"][name]["phases"]
        busiest = max((p for k, p in phases.items() if k.startswith("grpc_closed")),
                      key=lambda p: p["throughput_per_s"], default=None)
        if busiest:
            st = busiest["server_stages"]
            ax[1, 1].bar(np.arange(len(STAGES)) + i * width, [st.get(f"{s}_ms") or 0 for s in STAGES], width,
                         color=colours[name], label=f"{name} (gRPC c={busiest['concurrency']}, "
                         f"mean batch {st.get('mean_batch')})")
    ax[1, 1].set_xticks(np.arange(len(STAGES)) + width * (len(names) - 1) / 2, STAGES)
    ax[1, 1].set(ylabel="ms per request (inference: per batch run)",
                 title="where the server's time goes (busiest gRPC run)")
    for a in ax.flat:
        a.grid(True, which="both", alpha=0.3)
        a.legend(fontsize=7)
    m = report["machine"]
    fig.suptitle(f"grasp service on {m.get('gpu') or 'no GPU'}, {m['cpus']} CPUs ({m['cpu_model']})"
                 f"{' -- QUICK CHECK, not a GPU figure' if report['plan']['quick'] else ''}", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=PLOT_DPI)
    plt.close(fig)


def _attempt(report: dict, what: str, fn, *args):
    """Run one phase; a failure is recorded in ``report["errors"]`` and the run goes on (one device session)."""
    try:
        return fn(*args)
    except (ProviderError, RuntimeError, OSError, ValueError, grpc.RpcError, httpx.HTTPError) as e:
        report.setdefault("errors", []).append(f"{what}: {type(e).__name__}: {e}")
        print(f"FAILED {what}: {e}", flush=True)
        return None


def _parity_phase(model: Path, plan: Plan, trt_cache: Path, data: Path, subset: str) -> dict:
    if not data.is_dir():
        return {"skipped": f"no Cornell crops at {data}"}
    images, gts = validation_images(data, plan.parity_limit, subset=subset)
    p = parity(model, images, gts, Placement(plan.provider, plan.device_id, "fp16", trt_cache))
    print(f"  {p['images']} images: max score diff {p['outputs']['max_score_diff']:.4f}, top-1 agreement "
          f"{p['top1_agreement']:.3f}, top-1 {p['accuracy']['reference']['top1']:.4f} (fp32) vs "
          f"{p['accuracy']['test']['top1']:.4f}: {'PASS' if p['passed'] else 'FAIL'}", flush=True)
    return p


def run(a: argparse.Namespace, save) -> dict:
    """The whole plan; ``save(report)`` is called after every phase, so a run cut short leaves its results."""
    from service.engine import find_model  # onnxruntime, imported where it is used (as below)

    models_dir = a.models
    model = find_model(models_dir, MODEL).path
    with tempfile.TemporaryDirectory(prefix="grasp-trt-") as tmp:
        trt_cache = Path(tmp)
        clock = Clock(a.budget_s)
        have = available_providers()
        if not a.quick and PROVIDERS["cuda"] not in have:
            raise SystemExit(f"bench_gpu: CUDAExecutionProvider is not in this onnxruntime build ({have}); install "
                             "onnxruntime-gpu (the gpu extra) on a GPU host, or run --quick on the CPU")
        import onnxruntime

        gpu = gpu_name()
        print(f"GPU: {gpu}; onnxruntime {onnxruntime.__version__} {have}", flush=True)
        provider, why = ("cpu", "quick check") if a.quick else pick_provider(
            a.provider, model, a.device_id, a.precision, trt_cache, max(a.batches))
        plan = make_plan(a, provider, trt_cache)
        print(f"provider {provider} ({why}), precision {plan.precision}", flush=True)
        report: dict = {"machine": {**machine(), "gpu": gpu, "onnxruntime": onnxruntime.__version__,
                                    "onnxruntime_providers": have},
                        "plan": {**{k: v for k, v in vars(plan).items() if k != "sides"}, "provider_choice": why},
                        "frames": {}, "network": [], "service": {}}
        size = 224
        print(f"network throughput vs batch size {plan.batches} ...", flush=True)
        for i, (provider, precision) in enumerate(plan.net_placements):
            placement = Placement(provider, plan.device_id, precision, trt_cache)
            for io_binding in ((False, True) if i == 0 else (False,)):
                est = len(plan.batches) * (plan.net_seconds + 0.5) + (60 if provider == "tensorrt" else 5)
                if clock.allows(f"network {provider}:{precision}", est):
                    net = _attempt(report, f"network {provider}:{precision}", net_throughput, model, placement,
                                   plan.batches, plan.net_seconds, io_binding, size)
                    if net:
                        report["network"].append(net)
                    save(report)
        if plan.precision == "fp16" and clock.allows("fp16 parity", 60):
            print(f"fp16 parity on {plan.parity_limit or 'all'} validation images ...", flush=True)
            report["parity"] = _attempt(report, "fp16 parity", _parity_phase, model, plan, trt_cache, a.data,
                                        a.data_subset)
            save(report)
        frames = camera_frames(a.data)
        report["frames"] = {"size": [FRAME_W, FRAME_H], "count": len(frames),
                            "jpeg_bytes_mean": int(np.mean([len(f) for f in frames])),
                            "source": f"cornell crops scaled up ({a.data})" if a.data.is_dir() else "synthetic"}
        for name, env in plan.sides.items():
            runs = [(name, 1)] + ([(f"gpu-x{plan.replicas}", plan.replicas)] if name == "gpu" and plan.replicas > 1
                                  else [])
            for label, replicas in runs:
                print(f"service [{label}] ...", flush=True)
                report["service"][label] = _attempt(report, f"service {label}", service_side, label, env,
                                                    models_dir, frames, plan, clock, replicas) or {}
                save(report)
        report["targets"] = targets(report)
        report["skipped"] = clock.skipped
        report["total_s"] = round(clock.elapsed, 1)
    return report


def _ints(s: str) -> list[int]:
    return [int(v) for v in s.split(",") if v]


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="a check on the CPU in about a minute (no GPU figure)")
    p.add_argument("--provider", choices=["auto", "cuda", "tensorrt"], default="auto",
                   help="the GPU side's provider (auto: TensorRT when usable, else CUDA)")
    p.add_argument("--precision", choices=["fp32", "fp16"], default="fp16")
    p.add_argument("--device-id", type=int, default=0)
    p.add_argument("--models", type=Path, default=REPO / "models")
    p.add_argument("--batches", type=_ints, default=[1, 4, 16, 32, 64, 128])
    p.add_argument("--net-seconds", type=float, default=1.0, help="per batch size and placement")
    p.add_argument("--data", type=Path, default=CORNELL, help="Cornell crops: parity images and camera frames")
    p.add_argument("--data-subset", choices=["val", "all"], default="val",
                   help="all: --data holds only the validation split (python -m grasp.evaluation.parity "
                   "--export-split DIR), e.g. carried to a GPU host")
    p.add_argument("--parity-limit", type=int, default=0, help="validation images for fp16 parity (0: all)")
    p.add_argument("--streams", type=_ints, default=[1, 8, 32], help="concurrent 40 FPS gRPC streams")
    p.add_argument("--fps", type=float, default=40.0)
    p.add_argument("--concurrency", type=_ints, default=[32, 128], help="closed-loop clients, gRPC and HTTP")
    p.add_argument("--seconds", type=float, default=6.0, help="measured seconds per service phase")
    p.add_argument("--warmup", type=float, default=1.5, help="seconds per service phase sent but not counted")
    p.add_argument("--client-procs", type=int, default=max(1, min(8, (os.cpu_count() or 2) // 2)))
    p.add_argument("--replicas", type=int, default=4, help="GPU service processes for the replicated closed loops "
                   "(1: none)")
    p.add_argument("--skip-cpu-service", action="store_true", help="leave out the CPU service beside the GPU one")
    p.add_argument("--budget-s", type=float, default=480.0, help="skip phases that would end later than this")
    p.add_argument("--out", type=Path, default=REPO / "runs" / "bench" / "gpu.json",
                   help="JSON report; the plot goes beside it (.png)")
    return p.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    a = parse_args(argv)
    a.out.parent.mkdir(parents=True, exist_ok=True)
    report = run(a, lambda r: a.out.write_text(json.dumps(r, indent=2)))
    a.out.write_text(json.dumps(report, indent=2))
    png = a.out.with_suffix(".png")
    plot(report, png)
    print(f"targets: {report['targets']}")
    if report.get("errors"):
        print(f"errors: {report['errors']}")
    print(f"total {report['total_s']} s; skipped: {report['skipped'] or 'nothing'}")
    print(f"report: {a.out}\nplot: {png}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
