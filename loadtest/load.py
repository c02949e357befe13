"""Load generator for the grasp service (issue 7): open loop and closed loop, HTTP and gRPC streams.

One command runs a plan of phases against a running service (``--http URL``,
``--grpc HOST:PORT``) or against one it starts itself (``--start-service``):

* **open loop** at each rate of ``--rates`` (requests or frames per second, in
  total): HTTP ``POST /grasps`` requests, or frames spread over ``--streams``
  gRPC ``DetectStream`` streams, sent at their *intended* times (constant or
  Poisson arrivals) whatever the server does.  Latency runs from the intended
  send time to the response, so a slow server cannot hide its queueing
  (no coordinated omission).  A frame the server dropped in favour of a newer
  one (the stream's latest-frame policy) is counted, not timed.
* **closed loop** at each concurrency of ``--concurrency``: that many HTTP
  clients, or that many gRPC streams, each sending its next request when the
  previous one is answered (the intended send time is then the actual one).
  An HTTP client answered 429 waits what ``Retry-After`` asks, with capped,
  jittered exponential backoff (``rawhttp.Backoff``), before its next request.

Each phase has ``--warmup`` seconds whose requests are sent but not counted, then
``--duration`` measured seconds.  Per phase the report holds throughput, latency
percentiles, how late the client itself sent (``client_send_lag``: large values
mean the load generator, not the server, was the bottleneck), outcomes by error,
and what the server's ``/metrics`` counted meanwhile (rejections by reason,
stream frames).  Writes a JSON report and a PNG plot (latency percentiles and
throughput against load).  It shares its camera frames (640x480 JPEG), latency
summary and service launcher with the issue-4 benchmark ``loadtest/bench.py``.

Usage (from any directory)::

    python loadtest/load.py --start-service --rates 10,20,40 --concurrency 1,2,4,8,16 \\
        --duration 10 --out runs/load/load.json
    python loadtest/load.py --http http://127.0.0.1:8000 --grpc 127.0.0.1:50051 --protocols http,grpc

The client runs wherever it is started; on the server's machine it takes CPU from it.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import platform
import random
import time
from collections import Counter
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field
from pathlib import Path

import grpc
import httpx
import numpy as np
from bench import FRAME_H, FRAME_W, Server, camera_frames, percentiles
from prometheus_client.parser import text_string_to_metric_families
from rawhttp import Backoff
from reports import report_args

from grasp_rpc.v1 import grasp_pb2, grasp_pb2_grpc

REPO = Path(__file__).resolve().parent.parent
DEFAULT_OUT = REPO / "runs" / "load" / "load.json"
PROTOCOLS = ("http", "grpc")
MODES = ("open", "closed")
OK = "ok"
MS = 1000.0
START_DELAY_S = 0.2  # from planning a phase to its first intended send
REQUEST_TIMEOUT_S = 30.0
DRAIN_TIMEOUT_S = 60.0  # after the last send, time for the answers to arrive
MAX_CONNECTIONS = 512
PAUSE_S = 1.0  # between phases, for queues to empty
STREAM_ID_STRIDE = 1 << 32  # frame_id = stream * stride + frame index
SERVER_COUNTERS = ("grasp_rejections_total", "grasp_stream_frames_total")
PLOT_PERCENTILES = ("p50_ms", "p95_ms", "p99_ms")
PLOT_DPI = 110


@dataclass
class Recorder:
    """Samples of one phase; those intended before ``measure_from`` (the warm-up) are not counted."""

    measure_from: float
    latencies: list[float] = field(default_factory=list)
    lags: list[float] = field(default_factory=list)
    server_totals: list[float] = field(default_factory=list)
    ok_done: list[float] = field(default_factory=list)  # completion times of every OK answer, warm-up included
    outcomes: Counter = field(default_factory=Counter)

    def record(self, intended: float, sent: float, done: float, outcome: str,
               server_total_s: float | None = None) -> None:
        if outcome == OK:
            self.ok_done.append(done)
        if intended < self.measure_from:
            return
        self.outcomes[outcome] += 1
        self.lags.append(sent - intended)
        if outcome == OK:
            self.latencies.append(done - intended)
            if server_total_s is not None:
                self.server_totals.append(server_total_s)

    def answered_per_s(self, duration: float) -> float:
        """OK answers completed inside the measured window, per second (what the server delivered)."""
        end = self.measure_from + duration
        return sum(1 for t in self.ok_done if self.measure_from <= t < end) / duration


@dataclass(frozen=True)
class Request:
    """What every request of a run sends besides the image."""

    model: str
    top_k: int
    scale: float | None

    def http_params(self) -> dict[str, str]:
        params = {"model": self.model, "top_k": str(self.top_k)}
        if self.scale is not None:
            params["scale"] = str(self.scale)
        return params

    def frame(self, frame_id: int, image: bytes) -> grasp_pb2.Frame:
        return grasp_pb2.Frame(frame_id=frame_id, capture_time_ns=time.time_ns(), image=image, model=self.model,
                               top_k=self.top_k, scale=self.scale or 0.0)


def arrival_offsets(rate: float, seconds: float, poisson: bool, seed: int = 0) -> np.ndarray:
    """Intended send times (n,) in seconds from the phase start: constant spacing or Poisson arrivals."""
    n = int(round(rate * seconds))
    if not poisson:
        return np.arange(n) / rate
    gaps = np.random.default_rng(seed).exponential(1.0 / rate, n)
    return np.concatenate([[0.0], np.cumsum(gaps[:-1])]) if n else gaps


async def _sleep_until(t: float) -> None:
    delay = t - time.perf_counter()
    if delay > 0:
        await asyncio.sleep(delay)


# ------------------------------------------------------------------ HTTP


async def _http_one(client: httpx.AsyncClient, req: Request, image: bytes, intended: float,
                    rec: Recorder) -> httpx.Response | None:
    """One POST /grasps, recorded; the response (None when there was none)."""
    sent = time.perf_counter()
    server_s = None
    r = None
    try:
        r = await client.post("/grasps", content=image, params=req.http_params(),
                              headers={"Content-Type": "image/jpeg"})
        outcome = f"http_{r.status_code}"
        if r.status_code == 200:
            body = r.json()
            outcome, server_s = OK, body["timing_ms"]["total"] / MS
    except httpx.HTTPError as e:
        outcome = type(e).__name__
    rec.record(intended, sent, time.perf_counter(), outcome, server_s)
    return r


def _http_client(url: str) -> httpx.AsyncClient:
    limits = httpx.Limits(max_connections=MAX_CONNECTIONS, max_keepalive_connections=MAX_CONNECTIONS)
    return httpx.AsyncClient(base_url=url, limits=limits, timeout=REQUEST_TIMEOUT_S)


async def http_open(url: str, req: Request, frames: list[bytes], rate: float, warmup: float, duration: float,
                    poisson: bool) -> tuple[Recorder, dict]:
    """POST /grasps at ``rate`` per second, each at its intended time."""
    async with _http_client(url) as client:
        start = time.perf_counter() + START_DELAY_S
        rec = Recorder(start + warmup)
        tasks = []
        for i, offset in enumerate(arrival_offsets(rate, warmup + duration, poisson)):
            intended = start + float(offset)
            await _sleep_until(intended)
            tasks.append(asyncio.create_task(_http_one(client, req, frames[i % len(frames)], intended, rec)))
        await asyncio.wait_for(asyncio.gather(*tasks), DRAIN_TIMEOUT_S + REQUEST_TIMEOUT_S)
    return rec, {}


async def http_closed(url: str, req: Request, frames: list[bytes], concurrency: int, warmup: float,
                      duration: float) -> tuple[Recorder, dict]:
    """``concurrency`` clients, each posting its next image when the previous one is answered (after a
    429, when its ``Retry-After`` and the backoff say)."""
    async with _http_client(url) as client:
        start = time.perf_counter()
        rec = Recorder(start + warmup)
        end = start + warmup + duration

        async def worker(k: int) -> None:
            i = k
            backoff = Backoff(rng=random.Random(k))
            while (now := time.perf_counter()) < end:
                r = await _http_one(client, req, frames[i % len(frames)], now, rec)
                i += concurrency
                wait = backoff.after(r.status_code if r is not None else None,
                                     r.headers.get("retry-after") if r is not None else None)
                if wait:
                    await asyncio.sleep(min(wait, max(0.0, end - time.perf_counter())))

        await asyncio.gather(*(worker(k) for k in range(concurrency)))
    return rec, {}


# ------------------------------------------------------------------ gRPC streams


@dataclass
class StreamTotals:
    """Frames of every stream of a phase, warm-up included: sent = answered + dropped (+ lost on error)."""

    sent: int = 0
    answered: int = 0
    dropped: int = 0  # never answered: the server replaced them by a newer frame
    server_dropped_before: int = 0  # what the server's last results said it dropped
    stream_errors: Counter = field(default_factory=Counter)

    def as_dict(self) -> dict:
        return {"sent": self.sent, "answered": self.answered, "dropped": self.dropped,
                "server_dropped_before": self.server_dropped_before, "stream_errors": dict(self.stream_errors)}


def _result_outcome(res: grasp_pb2.GraspResult) -> str:
    return res.error.code if res.HasField("error") and res.error.code else OK


def _server_total_s(res: grasp_pb2.GraspResult) -> float:
    return res.timing.total_ms / MS


async def stream_open(stub: grasp_pb2_grpc.GraspDetectorStub, req: Request, frames: list[bytes], stream: int,
                       offsets: np.ndarray, start: float, rec: Recorder, totals: StreamTotals) -> None:
    call = stub.DetectStream(timeout=float(offsets[-1]) + DRAIN_TIMEOUT_S if len(offsets) else None)
    pending: dict[int, tuple[float, float]] = {}  # frame_id -> (intended, sent)
    last_dropped = 0

    async def read() -> None:
        nonlocal last_dropped
        async for res in call:
            done = time.perf_counter()
            intended, sent = pending.pop(res.frame_id, (None, None))
            if intended is None:
                continue
            totals.answered += 1
            last_dropped = res.dropped_before
            rec.record(intended, sent, done, _result_outcome(res), _server_total_s(res))

    reader = asyncio.create_task(read())
    try:
        for i, offset in enumerate(offsets):
            intended = start + float(offset)
            await _sleep_until(intended)
            frame_id = stream * STREAM_ID_STRIDE + i
            pending[frame_id] = (intended, time.perf_counter())
            totals.sent += 1
            await call.write(req.frame(frame_id, frames[i % len(frames)]))
        await call.done_writing()
        await reader
    except grpc.aio.AioRpcError as e:
        totals.stream_errors[e.code().name] += 1
        for intended, sent in pending.values():
            rec.record(intended, sent, time.perf_counter(), e.code().name)
        pending.clear()
    finally:
        reader.cancel()
    totals.dropped += len(pending)
    totals.server_dropped_before += last_dropped


async def grpc_open(target: str, req: Request, frames: list[bytes], rate: float, streams: int, warmup: float,
                    duration: float, poisson: bool) -> tuple[Recorder, dict]:
    """``rate`` frames per second in total over ``streams`` DetectStream calls, each frame at its intended time."""
    async with grpc.aio.insecure_channel(target) as channel:
        stub = grasp_pb2_grpc.GraspDetectorStub(channel)
        await channel.channel_ready()
        start = time.perf_counter() + START_DELAY_S
        rec, totals = Recorder(start + warmup), StreamTotals()
        per_stream = rate / streams
        await asyncio.gather(*(
            stream_open(stub, req, frames, s, arrival_offsets(per_stream, warmup + duration, poisson, seed=s)
                         + s / rate, start, rec, totals)
            for s in range(streams)))
    return rec, {"streams": streams, "frames": totals.as_dict()}


async def grpc_closed(target: str, req: Request, frames: list[bytes], concurrency: int, warmup: float,
                      duration: float) -> tuple[Recorder, dict]:
    """``concurrency`` DetectStream calls, each sending its next frame when the previous result arrives."""
    async with grpc.aio.insecure_channel(target) as channel:
        stub = grasp_pb2_grpc.GraspDetectorStub(channel)
        await channel.channel_ready()
        start = time.perf_counter()
        rec, totals = Recorder(start + warmup), StreamTotals()
        end = start + warmup + duration

        async def stream(s: int) -> None:
            call = stub.DetectStream(timeout=warmup + duration + DRAIN_TIMEOUT_S)
            i = 0
            try:
                while (now := time.perf_counter()) < end:
                    totals.sent += 1
                    await call.write(req.frame(s * STREAM_ID_STRIDE + i, frames[(s + i) % len(frames)]))
                    res = await call.read()
                    if res is grpc.aio.EOF:
                        break
                    totals.answered += 1
                    rec.record(now, now, time.perf_counter(), _result_outcome(res), _server_total_s(res))
                    i += 1
                await call.done_writing()
                while await call.read() is not grpc.aio.EOF:
                    pass
            except grpc.aio.AioRpcError as e:
                totals.stream_errors[e.code().name] += 1
                rec.record(now, now, time.perf_counter(), e.code().name)

        await asyncio.gather(*(stream(s) for s in range(concurrency)))
    return rec, {"streams": concurrency, "frames": totals.as_dict()}


# ------------------------------------------------------------------ server counters


def server_counters(url: str | None) -> dict[str, dict[str, float]]:
    """``{metric: {label value: count}}`` of the server's rejection and stream counters ({} without HTTP)."""
    if not url:
        return {}
    try:
        text = httpx.get(f"{url}/metrics", timeout=REQUEST_TIMEOUT_S).text
    except httpx.HTTPError:
        return {}
    out: dict[str, dict[str, float]] = {name: {} for name in SERVER_COUNTERS}
    for family in text_string_to_metric_families(text):
        for s in family.samples:
            if s.name in out:
                key = s.labels.get("reason") or s.labels.get("outcome") or ""
                out[s.name][key] = s.value
    return out


def _delta(after: dict, before: dict) -> dict:
    return {name: {k: v - before.get(name, {}).get(k, 0.0) for k, v in series.items()
                   if v - before.get(name, {}).get(k, 0.0)}
            for name, series in after.items()}


# ------------------------------------------------------------------ the plan


@dataclass(frozen=True)
class Phase:
    protocol: str  # "http" | "grpc"
    mode: str  # "open" | "closed"
    load: float  # rate per second (open) or concurrency (closed)

    @property
    def label(self) -> str:
        unit = "/s" if self.mode == "open" else " concurrent"
        return f"{self.protocol} {self.mode} {self.load:g}{unit}"


def plan(protocols: list[str], modes: list[str], rates: list[float], concurrency: list[int]) -> list[Phase]:
    phases = []
    for protocol in protocols:
        if "open" in modes:
            phases += [Phase(protocol, "open", r) for r in rates]
        if "closed" in modes:
            phases += [Phase(protocol, "closed", c) for c in concurrency]
    return phases


def run_phase(phase: Phase, args: argparse.Namespace, url: str | None, target: str | None,
              frames: list[bytes]) -> dict:
    req = Request(args.model, args.top_k, args.scale)
    runners: dict[tuple[str, str], Callable[[], Awaitable[tuple[Recorder, dict]]]] = {
        ("http", "open"): lambda: http_open(url, req, frames, phase.load, args.warmup, args.duration,
                                            args.poisson),
        ("http", "closed"): lambda: http_closed(url, req, frames, int(phase.load), args.warmup, args.duration),
        ("grpc", "open"): lambda: grpc_open(target, req, frames, phase.load, args.streams, args.warmup,
                                            args.duration, args.poisson),
        ("grpc", "closed"): lambda: grpc_closed(target, req, frames, int(phase.load), args.warmup,
                                                args.duration),
    }
    before = server_counters(url)
    rec, extra = asyncio.run(runners[(phase.protocol, phase.mode)]())
    counted = sum(rec.outcomes.values())
    return {
        "protocol": phase.protocol, "mode": phase.mode, "load": phase.load,
        "offered_per_s": phase.load if phase.mode == "open" else None,
        "measured_s": args.duration, "requests": counted, "outcomes": dict(rec.outcomes),
        "throughput_per_s": round(rec.answered_per_s(args.duration), 2),
        "latency": percentiles(rec.latencies), "server_total": percentiles(rec.server_totals),
        "client_send_lag": percentiles(rec.lags),
        "server": _delta(server_counters(url), before), **extra,
    }


def machine() -> dict:
    model = ""
    cpuinfo = Path("/proc/cpuinfo")
    if cpuinfo.exists():
        model = next((line.split(":", 1)[1].strip() for line in cpuinfo.read_text().splitlines()
                      if line.startswith("model name")), "")
    return {"cpus": os.cpu_count(), "cpu_model": model, "platform": platform.platform(),
            "python": platform.python_version(), "load_avg_at_start": os.getloadavg()}


def run(args: argparse.Namespace) -> dict:
    frames = camera_frames()
    server = Server(args.models, {}) if args.start_service else None
    url = server.url if server else args.http
    target = server.grpc_target if server else args.grpc
    protocols = [p for p in args.protocols if (p == "http" and url) or (p == "grpc" and target)]
    try:
        models = {}
        if url:
            with httpx.Client(base_url=url, timeout=REQUEST_TIMEOUT_S) as c:
                models = {m: c.get(f"/v2/models/{m}").json()["versions"][0] for m in c.get("/v2").json()["models"]}
        report = {"machine": machine(), "target": {"http": url, "grpc": target, "models": models},
                  "frames": {"size": [FRAME_W, FRAME_H], "count": len(frames),
                             "jpeg_bytes_mean": int(np.mean([len(f) for f in frames]))},
                  "args": report_args(args), "phases": []}
        for phase in plan(protocols, args.modes, args.rates, args.concurrency):
            print(f"{phase.label}: {args.warmup:g} s warm-up + {args.duration:g} s ...", flush=True)
            result = run_phase(phase, args, url, target, frames)
            report["phases"].append(result)
            print("   " + summary_line(result), flush=True)
            time.sleep(PAUSE_S)
    finally:
        if server:
            server.stop()
    return report


def summary_line(r: dict) -> str:
    lat = r["latency"]
    dropped = f", dropped {r['frames']['dropped']}" if "frames" in r else ""
    return (f"{r['throughput_per_s']:7.1f}/s  p50 {lat.get('p50_ms', '-')}  p95 {lat.get('p95_ms', '-')}  "
            f"p99 {lat.get('p99_ms', '-')} ms (server p99 {r['server_total'].get('p99_ms', '-')})  "
            f"send lag p99 {r['client_send_lag'].get('p99_ms', '-')} ms  "
            f"outcomes {r['outcomes']}{dropped}")


# ------------------------------------------------------------------ plot


def plot(report: dict, path: Path) -> None:
    """Latency percentiles (log scale) and throughput against load, one row per mode, a line per protocol."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    modes = [m for m in MODES if any(p["mode"] == m for p in report["phases"])]
    fig, axes = plt.subplots(len(modes), 2, figsize=(11, 4 * len(modes)), squeeze=False)
    styles = {"p50_ms": ":", "p95_ms": "--", "p99_ms": "-"}
    colours = {"http": "tab:blue", "grpc": "tab:orange"}
    for row, mode in zip(axes, modes, strict=True):
        for protocol in PROTOCOLS:
            runs = sorted((p for p in report["phases"] if p["mode"] == mode and p["protocol"] == protocol),
                          key=lambda p: p["load"])
            if not runs:
                continue
            x = [p["load"] for p in runs]
            for q in PLOT_PERCENTILES:
                y = [p["latency"].get(q, np.nan) for p in runs]
                row[0].plot(x, y, styles[q], color=colours[protocol], marker="o", label=f"{protocol} {q[:-3]}")
            row[1].plot(x, [p["throughput_per_s"] for p in runs], color=colours[protocol], marker="o",
                        label=f"{protocol} answered")
        xlabel = "offered load (requests or frames / s)" if mode == "open" else "concurrency (clients or streams)"
        row[0].set(xlabel=xlabel, ylabel="latency from intended send (ms)", yscale="log",
                   title=f"{mode} loop: latency")
        row[1].set(xlabel=xlabel, ylabel="answered per second", title=f"{mode} loop: throughput")
        if mode == "open":
            top = max(p["load"] for p in report["phases"] if p["mode"] == "open")
            row[1].plot([0, top], [0, top], color="grey", lw=0.8, label="offered")
        for ax in row:
            ax.grid(True, which="both", alpha=0.3)
            ax.legend(fontsize=8)
    m = report["machine"]
    fig.suptitle(f"grasp service load test: {m['cpus']} CPUs ({m['cpu_model']}), "
                 f"{report['frames']['size'][0]}x{report['frames']['size'][1]} JPEG", fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=PLOT_DPI)
    plt.close(fig)


# ------------------------------------------------------------------ main


def _floats(s: str) -> list[float]:
    return [float(v) for v in s.split(",") if v]


def _ints(s: str) -> list[int]:
    return [int(v) for v in s.split(",") if v]


def _names(allowed: tuple[str, ...]) -> Callable[[str], list[str]]:
    def parse(s: str) -> list[str]:
        names = [v for v in s.split(",") if v]
        bad = set(names) - set(allowed)
        if bad:
            raise argparse.ArgumentTypeError(f"{sorted(bad)} not in {list(allowed)}")
        return names
    return parse


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                epilog="See docs/OPERATIONS.md for measured figures.")
    where = p.add_argument_group("target (one of)")
    where.add_argument("--start-service", action="store_true",
                       help="start `python -m service` on free loopback ports for the run (GRASP_* env applies)")
    where.add_argument("--http", help="base URL of a running service, e.g. http://127.0.0.1:8000")
    where.add_argument("--grpc", help="gRPC target of a running service, e.g. 127.0.0.1:50051")
    p.add_argument("--models", type=Path, default=REPO / "models", help="with --start-service: models to serve")
    p.add_argument("--protocols", type=_names(PROTOCOLS), default=list(PROTOCOLS), help="http,grpc")
    p.add_argument("--modes", type=_names(MODES), default=list(MODES), help="open,closed")
    p.add_argument("--rates", type=_floats, default=[10.0, 20.0, 40.0],
                   help="open loop: requests (HTTP) or frames (gRPC) per second, in total")
    p.add_argument("--concurrency", type=_ints, default=[1, 2, 4, 8, 16],
                   help="closed loop: clients (HTTP) or streams (gRPC)")
    p.add_argument("--streams", type=int, default=1, help="open loop over gRPC: streams sharing the rate")
    p.add_argument("--poisson", action="store_true", help="open loop: Poisson arrivals instead of constant")
    p.add_argument("--duration", type=float, default=10.0, help="measured seconds per phase")
    p.add_argument("--warmup", type=float, default=2.0, help="seconds per phase sent but not counted")
    p.add_argument("--model", default="multi", help='"multi" or "single"')
    p.add_argument("--top-k", type=int, default=5)
    p.add_argument("--scale", type=float, default=None, help="network px per frame px (default: the model's)")
    p.add_argument("--out", type=Path, default=DEFAULT_OUT, help="JSON report; the plot goes beside it (.png)")
    args = p.parse_args(argv)
    if not (args.start_service or args.http or args.grpc):
        p.error("give --start-service, or --http and/or --grpc of a running service")
    if args.start_service and (args.http or args.grpc):
        p.error("--start-service starts its own service: leave out --http/--grpc")
    if args.duration <= 0 or args.warmup < 0 or args.streams < 1 or min(args.rates + [1]) <= 0 \
            or min(args.concurrency + [1]) < 1:
        p.error("durations, rates, streams and concurrency must be positive")
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    report = run(args)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=2))
    png = args.out.with_suffix(".png")
    plot(report, png)
    print(f"report: {args.out}\nplot: {png}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
