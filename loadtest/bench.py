"""Benchmark of the grasp service (issue 4, part 10): not a test; writes a JSON report and prints a summary.

Runs ``python -m service`` as a separate process on loopback and measures:

a. one gRPC ``DetectStream`` at ``--stream-fps`` (40) of 640x480 JPEG frames for
   ``--stream-seconds`` (60): per-frame latency from the frame's *intended* send
   time (open loop, no coordinated omission) to its result; dropped frames;
b. ``POST /grasps`` with 640x480 JPEG frames at the default scale, closed loop at
   each ``--concurrency`` (1..16): throughput and p50/p95/p99; the knee is the
   lowest concurrency reaching 95 % of the best throughput; once per engine
   configuration in ``--engines`` (parallel sessions vs micro-batching); (a), (c)
   and the ratio in (d) then run on the service's default one (``parallel``);
c. 2x overload: open-loop arrivals at twice the knee throughput; latency of
   accepted and of rejected (429) requests from their intended send time;
e. with ``--tls-dir DIR`` (``ca.crt``, ``server.crt``, ``server.key``, as docs/SERVICE.md#security
   makes them): (b) once more on the default configuration over HTTPS with a bearer token, beside
   the plaintext sweep, and (a) over TLS with the token;
d. with ``--baseline-checkpoint CKPT``: the naive baseline, one image at a time,
   no batching, torch eager on that checkpoint (decode, frame, forward, rank in
   one loop), and the service serving the ONNX export of the *same* checkpoint
   (exported here with ``export.export_onnx``).  Without it the service serves
   ``--models`` and the baseline is skipped.

Usage (from any directory)::

    python loadtest/bench.py --baseline-checkpoint runs/multigrasp/best.pt --out runs/bench/service.json

The client runs on the same machine as the server and takes CPU from it; HTTP goes through the lean
``rawhttp`` client (about a third of httpx's CPU per request), and the report gives both processes' CPU.
"""

from __future__ import annotations

import argparse
import asyncio
import io
import json
import os
import re
import secrets
import signal
import ssl
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import grpc
import httpx
import numpy as np
import rawhttp
from PIL import Image
from prometheus_client.parser import text_string_to_metric_families
from reports import report_args

from grasp.framing import DEFAULT_SCALE, frame_to_input
from grasp.postprocess import rank_grasps
from grasp_rpc.v1 import grasp_pb2, grasp_pb2_grpc
from service.descriptors import file_limit_setter

REPO = Path(__file__).resolve().parent.parent
CORNELL = REPO.parent / "shared" / "data" / "cornell-crops"
FRAME_W, FRAME_H = 640, 480
JPEG_QUALITY = 90
N_FRAMES = 16
LISTENING = re.compile(r"listening: HTTP on (https?)://([\d.]+):(\d+) .* gRPC on ([\d.]+):(\d+)")
START_TIMEOUT_S = 120.0
KNEE_FRACTION = 0.95
OVERLOAD_FACTOR = 2.0
WARMUP_REQUESTS = 20
JPEG = "image/jpeg"
OPEN_LOOP_CONNECTIONS = 512
MS = 1000.0
PERCENTILES = (50, 90, 95, 99)
UTIME_FIELD, STIME_FIELD = 11, 12  # in /proc/PID/stat after the ")" of the command name
# Engine configurations compared in (b); the service default is the one docs/SERVICE.md picks.
DEFAULT_ENGINE = "parallel"
ENGINES = {
    "parallel": {"GRASP_SESSIONS": "2", "GRASP_INTRA_OP_THREADS": "1", "GRASP_MAX_BATCH": "1",
                 "GRASP_MAX_WAIT_MS": "0"},
    "batch": {"GRASP_SESSIONS": "1", "GRASP_INTRA_OP_THREADS": "2", "GRASP_MAX_BATCH": "8",
              "GRASP_MAX_WAIT_MS": "2"},
}


def cpu_seconds(pid: int) -> float:
    """User + system CPU seconds of process ``pid`` so far (all its threads)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[UTIME_FIELD]) + int(fields[STIME_FIELD])) / os.sysconf("SC_CLK_TCK")


def cpu_cost(cpu_s: float, n: int) -> dict[str, float | None]:
    """CPU ms per request and what it implies for an otherwise idle machine of this many cores."""
    if not n:
        return {"cpu_ms_per_request": None, "idle_machine_ceiling_per_s": None}
    per = cpu_s / n
    return {"cpu_ms_per_request": round(per * MS, 2),
            "idle_machine_ceiling_per_s": round((os.cpu_count() or 1) / per, 1) if per else None}


def percentiles(seconds: list[float]) -> dict[str, float | int]:
    """Latency summary in ms."""
    if not seconds:
        return {"n": 0}
    a = np.asarray(seconds) * MS
    out: dict[str, float | int] = {"n": int(a.size), "mean_ms": round(float(a.mean()), 2)}
    for p in PERCENTILES:
        out[f"p{p}_ms"] = round(float(np.percentile(a, p)), 2)
    out["max_ms"] = round(float(a.max()), 2)
    return out


def camera_frames(root: Path = CORNELL) -> list[bytes]:
    """640x480 JPEG frames: Cornell crops under ``root`` scaled up (real image content), or synthetic ones
    without the data."""
    paths = sorted(root.glob("pcd*r.jpg"))[:: 311][:N_FRAMES] if root.is_dir() else []
    frames = []
    rng = np.random.default_rng(0)
    for i in range(N_FRAMES):
        if paths:
            img = Image.open(paths[i % len(paths)]).convert("RGB").resize((FRAME_W, FRAME_H), Image.BILINEAR)
        else:
            img = Image.fromarray(rng.integers(0, 256, (FRAME_H, FRAME_W, 3), dtype=np.uint8))
        buf = io.BytesIO()
        img.save(buf, format="JPEG", quality=JPEG_QUALITY)
        frames.append(buf.getvalue())
    return frames


@dataclass(frozen=True)
class Tls:
    """TLS on both ports and a bearer token: the server's files and what the clients need."""

    folder: Path
    token: str

    @classmethod
    def from_folder(cls, folder: Path) -> Tls:
        for name in ("ca.crt", "server.crt", "server.key"):
            if not (folder / name).is_file():
                raise SystemExit(f"--tls-dir {folder}: no {name} (docs/SERVICE.md#security makes them)")
        return cls(folder, secrets.token_urlsafe(32))

    def server_env(self) -> dict[str, str]:
        return {"GRASP_TLS_CERT_FILE": str(self.folder / "server.crt"),
                "GRASP_TLS_KEY_FILE": str(self.folder / "server.key"), "GRASP_ACCESS_TOKENS": self.token}

    def ssl_context(self) -> ssl.SSLContext:
        return ssl.create_default_context(cafile=self.folder / "ca.crt")

    @property
    def headers(self) -> dict[str, str]:
        return {"Authorization": f"Bearer {self.token}"}

    def grpc_credentials(self) -> grpc.ChannelCredentials:
        return grpc.composite_channel_credentials(
            grpc.ssl_channel_credentials((self.folder / "ca.crt").read_bytes()),
            grpc.access_token_call_credentials(self.token))


def _verify(tls: Tls | None) -> ssl.SSLContext | bool:
    return tls.ssl_context() if tls else True


class Server:
    """``python -m service`` on free loopback ports (TLS and a token with ``tls``)."""

    def __init__(self, models_dir: Path, env: dict[str, str], tls: Tls | None = None,
                 file_limit: int | None = None, code: Path | None = None) -> None:
        """``file_limit``: the service's ``RLIMIT_NOFILE``, soft and hard (``ulimit -n``); ``code``: a checkout
        whose ``service`` package to run (another commit's, to compare; default: this one's)."""
        self.tls = tls
        env = {**env, **(tls.server_env() if tls else {})}

        self.proc = subprocess.Popen(
            [sys.executable, "-m", "service", "--models", str(models_dir), "--host", "127.0.0.1",
             "--http-port", "0", "--grpc-port", "0"],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env={**os.environ, **env},
            preexec_fn=file_limit_setter(file_limit), cwd=code)
        self.log: list[str] = []
        found = threading.Event()
        self.url = self.grpc_target = ""

        def pump() -> None:
            assert self.proc.stdout is not None
            for line in self.proc.stdout:
                self.log.append(line)
                if m := LISTENING.search(line):
                    self.url = f"{m.group(1)}://{m.group(2)}:{m.group(3)}"
                    self.grpc_target = f"{m.group(4)}:{m.group(5)}"
                    found.set()

        threading.Thread(target=pump, daemon=True).start()
        if not found.wait(START_TIMEOUT_S):
            self.stop()
            raise RuntimeError("the service did not start:\n" + "".join(self.log))
        end = time.monotonic() + START_TIMEOUT_S
        with httpx.Client(base_url=self.url, verify=_verify(tls)) as c:
            while c.get("/v2/health/ready").status_code != 200:
                if time.monotonic() > end or self.proc.poll() is not None:
                    self.stop()
                    raise RuntimeError("the service did not become ready:\n" + "".join(self.log))
                time.sleep(0.05)

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(30)
            except subprocess.TimeoutExpired:
                self.proc.kill()


def request_buckets(url: str, tls: Tls | None = None) -> dict[tuple[str, str], dict[float, float]]:
    """The server's own request-latency histogram: (route, status) -> {upper bound s: cumulative count}."""
    with httpx.Client(base_url=url, verify=_verify(tls)) as c:
        text = c.get("/metrics").text
    out: dict[tuple[str, str], dict[float, float]] = {}
    for family in text_string_to_metric_families(text):
        if family.name != "grasp_request_duration_seconds":
            continue
        for sample in family.samples:
            if sample.name.endswith("_bucket") and sample.labels.get("protocol") == "http":
                key = (sample.labels["route"], sample.labels["status"])
                out.setdefault(key, {})[float(sample.labels["le"])] = sample.value
    return out


def server_quantiles(before: dict, after: dict, route: str, status: str) -> dict[str, float | int]:
    """Quantiles (ms) of the requests between two scrapes, interpolated within buckets like PromQL's
    ``histogram_quantile``: the server's view, without the client's own delays."""
    a, b = after.get((route, status), {}), before.get((route, status), {})
    bounds = sorted(a)
    counts = [a[le] - b.get(le, 0.0) for le in bounds]
    total = counts[-1] if counts else 0
    out: dict[str, float | int] = {"n": int(total)}
    for q in PERCENTILES:
        rank = q / 100 * total
        for i, (le, c) in enumerate(zip(bounds, counts, strict=True)):
            if total and c >= rank:
                lo, c_lo = (bounds[i - 1], counts[i - 1]) if i else (0.0, 0.0)
                if le == float("inf"):
                    out[f"p{q}_ms"] = round(lo * MS, 2)
                else:
                    out[f"p{q}_ms"] = round((lo + (le - lo) * (rank - c_lo) / max(c - c_lo, 1e-9)) * MS, 2)
                break
    return out


# ------------------------------------------------------------------ (a) gRPC stream


def stream_run(target: str, frames: list[bytes], fps: float, seconds: float, model: str, pid: int,
               tls: Tls | None = None) -> dict:
    """One DetectStream at ``fps`` (over TLS with the token with ``tls``): latency from each frame's
    intended send time to its result."""
    n = int(fps * seconds)
    channel = (grpc.secure_channel(target, tls.grpc_credentials()) if tls
               else grpc.insecure_channel(target))
    with channel:
        stub = grasp_pb2_grpc.GraspDetectorStub(channel)
        # Warm the channel and the stream path first.
        list(stub.DetectStream(iter([grasp_pb2.Frame(frame_id=i, image=frames[0], model=model)
                                     for i in range(3)]), timeout=60))
        start = time.perf_counter() + 0.2
        intended = [start + i / fps for i in range(n)]
        sent = [0.0] * n

        def gen():
            for i in range(n):
                delay = intended[i] - time.perf_counter()
                if delay > 0:
                    time.sleep(delay)
                sent[i] = time.perf_counter()
                yield grasp_pb2.Frame(frame_id=i, capture_time_ns=time.time_ns(), image=frames[i % len(frames)],
                                      model=model)

        received: dict[int, float] = {}
        errors: Counter = Counter()
        server_total_ms = []
        dropped = 0
        cpu0 = cpu_seconds(pid)
        for r in stub.DetectStream(gen(), timeout=seconds + 120):
            received[r.frame_id] = time.perf_counter()
            dropped = r.dropped_before
            if r.HasField("error"):
                errors[r.error.code] += 1
            else:
                server_total_ms.append(r.timing.total_ms / MS)
        cpu = cpu_seconds(pid) - cpu0
    lat = [received[i] - intended[i] for i in sorted(received)]
    lag = [sent[i] - intended[i] for i in range(n)]
    return {"fps": fps, "seconds": seconds, "frames_sent": n, "results": len(received),
            "server_cpu": cpu_cost(cpu, len(received)),
            "dropped_by_server": dropped, "missing": n - len(received), "errors": dict(errors),
            "latency_from_intended_send": percentiles(lat), "server_total": percentiles(server_total_ms),
            "client_send_lag": percentiles(lag)}


# ------------------------------------------------------------------ (b) HTTP closed loop


async def closed_loop(url: str, frames: list[bytes], concurrency: int, seconds: float, pid: int,
                      tls: Tls | None = None) -> dict:
    client = rawhttp.Client(url, concurrency, tls.ssl_context() if tls else None, tls.headers if tls else None)
    try:
        await asyncio.gather(*[client.post("/grasps", frames[0], JPEG) for _ in range(max(concurrency, 2))])
        lat: list[float] = []
        codes: Counter = Counter()
        before = request_buckets(url, tls)
        cpu0, client_cpu0 = cpu_seconds(pid), time.process_time()
        t0 = time.perf_counter()
        end = t0 + seconds

        async def worker(k: int) -> None:
            i = k
            while time.perf_counter() < end:
                t = time.perf_counter()
                r = await client.post("/grasps", frames[i % len(frames)], JPEG)
                codes[r.status] += 1
                if r.status == 200:
                    lat.append(time.perf_counter() - t)
                i += concurrency

        await asyncio.gather(*[worker(k) for k in range(concurrency)])
        elapsed = time.perf_counter() - t0
        cpu, client_cpu = cpu_seconds(pid) - cpu0, time.process_time() - client_cpu0
    finally:
        await client.aclose()
    return {"concurrency": concurrency, "seconds": round(elapsed, 2), "codes": dict(codes),
            "throughput_per_s": round(codes[200] / elapsed, 1), "latency": percentiles(lat),
            "server_cpu": cpu_cost(cpu, codes[200]), "client_cpu": cpu_cost(client_cpu, sum(codes.values())),
            "server_latency": server_quantiles(before, request_buckets(url, tls), "/grasps", "200")}


def sweep(url: str, frames: list[bytes], levels: list[int], seconds: float, pid: int,
          tls: Tls | None = None) -> dict:
    runs = [asyncio.run(closed_loop(url, frames, c, seconds, pid, tls)) for c in levels]
    best = max(r["throughput_per_s"] for r in runs)
    knee = next(r for r in runs if r["throughput_per_s"] >= KNEE_FRACTION * best)
    return {"runs": runs, "best_throughput_per_s": best, "knee": knee}


# ------------------------------------------------------------------ (c) overload, open loop


async def open_loop(url: str, frames: list[bytes], rate: float, seconds: float) -> dict:
    n = int(rate * seconds)
    client = rawhttp.Client(url, OPEN_LOOP_CONNECTIONS)
    accepted: list[float] = []
    rejected: list[float] = []
    codes: Counter = Counter()
    lag: list[float] = []
    try:
        await asyncio.gather(*[client.post("/grasps", frames[0], JPEG) for _ in range(WARMUP_REQUESTS)])
        before = request_buckets(url)
        start = time.perf_counter() + 0.2
        client_cpu0 = time.process_time()

        async def one(i: int) -> None:
            intended = start + i / rate
            await asyncio.sleep(max(0.0, intended - time.perf_counter()))
            lag.append(time.perf_counter() - intended)
            try:
                r = await client.post("/grasps", frames[i % len(frames)], JPEG)
            except (OSError, TimeoutError, rawhttp.ProtocolError) as e:
                codes[type(e).__name__] += 1
                return
            codes[r.status] += 1
            (accepted if r.status == 200 else rejected).append(time.perf_counter() - intended)

        await asyncio.gather(*[one(i) for i in range(n)])
        elapsed = time.perf_counter() - start
        client_cpu = time.process_time() - client_cpu0
    finally:
        await client.aclose()
    after = request_buckets(url)
    return {"offered_per_s": round(rate, 1), "seconds": round(elapsed, 2), "requests": n, "codes": dict(codes),
            "accepted_per_s": round(len(accepted) / elapsed, 1),
            "accepted_latency_from_intended_send": percentiles(accepted),
            "rejected_latency_from_intended_send": percentiles(rejected),
            "client_send_lag": percentiles(lag), "client_cpu": cpu_cost(client_cpu, n),
            "server_accepted": server_quantiles(before, after, "/grasps", "200"),
            "server_rejected": server_quantiles(before, after, "/grasps", "429")}


# ------------------------------------------------------------------ (d) naive torch baseline


def export_checkpoint(checkpoint: Path, out_dir: Path) -> str:
    """ONNX export of ``checkpoint`` into ``out_dir``; returns the model name."""
    from export import export_onnx  # needs torch: only the baseline path imports it

    tmp = out_dir / "export.onnx"
    report = export_onnx(checkpoint, tmp, version=f"bench-{checkpoint.name}")
    name = report.metadata["model_name"]
    tmp.rename(out_dir / f"{name}.onnx")
    return name


def torch_baseline(checkpoint: Path, frames: list[bytes], seconds: float) -> dict:
    """One image at a time, no batching, torch eager: decode, frame, forward, rank."""
    import torch

    from grasp.models import load_checkpoint

    model, _ = load_checkpoint(checkpoint)
    size = int(model.config.input_size)
    lat = []

    def one(data: bytes) -> None:
        rgb = np.asarray(Image.open(io.BytesIO(data)).convert("RGB"))
        net, framing = frame_to_input(rgb, size, DEFAULT_SCALE)
        x = torch.from_numpy(np.ascontiguousarray(net.transpose(2, 0, 1))[None].astype(np.float32))
        with torch.no_grad():
            rects, scores = model.predict(x)
        ranked = rank_grasps(rects[0].numpy(), scores[0].numpy())
        framing.to_frame(ranked.rects)

    for data in frames[:3]:
        one(data)
    cpu0 = time.process_time()
    t0 = time.perf_counter()
    i = 0
    while time.perf_counter() - t0 < seconds:
        t = time.perf_counter()
        one(frames[i % len(frames)])
        lat.append(time.perf_counter() - t)
        i += 1
    elapsed = time.perf_counter() - t0
    return {"torch_threads": torch.get_num_threads(), "throughput_per_s": round(i / elapsed, 1),
            "latency": percentiles(lat), "cpu": cpu_cost(time.process_time() - cpu0, i)}


# ------------------------------------------------------------------ main


@dataclass
class Args:
    models: Path
    baseline_checkpoint: Path | None
    stream_seconds: float
    stream_fps: float
    http_seconds: float
    concurrency: list[int]
    overload_seconds: float
    baseline_seconds: float
    engines: list[str]
    out: Path
    tls_dir: Path | None


def parse_args(argv: list[str] | None) -> Args:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--models", type=Path, default=REPO / "models", help="ONNX models to serve (default: shipped)")
    p.add_argument("--baseline-checkpoint", type=Path, help="torch checkpoint: export it, serve it, and compare "
                   "with torch eager on it")
    p.add_argument("--stream-seconds", type=float, default=60.0)
    p.add_argument("--stream-fps", type=float, default=40.0)
    p.add_argument("--http-seconds", type=float, default=10.0, help="per concurrency level")
    p.add_argument("--concurrency", default="1,2,4,8,16")
    p.add_argument("--overload-seconds", type=float, default=10.0)
    p.add_argument("--baseline-seconds", type=float, default=10.0)
    p.add_argument("--engines", default="parallel,batch", help=f"comma list of {sorted(ENGINES)}")
    p.add_argument("--out", type=Path, default=REPO / "runs" / "bench" / "service.json")
    p.add_argument("--tls-dir", type=Path, help="folder with ca.crt, server.crt, server.key: also measure the "
                   "default configuration over HTTPS / TLS with a bearer token")
    a = p.parse_args(argv)
    return Args(a.models, a.baseline_checkpoint, a.stream_seconds, a.stream_fps, a.http_seconds,
                [int(c) for c in a.concurrency.split(",")], a.overload_seconds, a.baseline_seconds,
                a.engines.split(","), a.out, a.tls_dir)


def model_versions(url: str) -> dict[str, str]:
    with httpx.Client(base_url=url) as c:
        return {name: c.get(f"/v2/models/{name}").json()["versions"][0] for name in c.get("/v2").json()["models"]}


def run(args: Args) -> dict:
    frames = camera_frames()
    report: dict = {"machine": {"cpus": os.cpu_count(), "load_avg_at_start": os.getloadavg(),
                                "note": "client and server share the machine"},
                    "frames": {"size": [FRAME_W, FRAME_H], "jpeg_bytes_mean": int(np.mean([len(f) for f in frames])),
                               "source": "cornell crops scaled up" if CORNELL.is_dir() else "synthetic"},
                    "args": report_args(args)}
    with tempfile.TemporaryDirectory() as tmp:
        models_dir, model = args.models, "multi"
        if args.baseline_checkpoint:
            try:
                name = export_checkpoint(args.baseline_checkpoint, Path(tmp))
                models_dir, model = Path(tmp), name.removesuffix("grasp")
            except Exception as e:  # a missing grasp.models / export API or a bad checkpoint
                print(f"baseline skipped: cannot export {args.baseline_checkpoint}: {e}")
                args.baseline_checkpoint = None
        if model != "multi":
            print("note: the stream and load runs use model", model)
        report["sweeps"] = {}
        for engine in args.engines:
            server = Server(models_dir, {**ENGINES[engine], "GRASP_DEFAULT_MODEL": model})
            try:
                report["models"] = model_versions(server.url)
                print(f"[{engine}] HTTP closed loop {args.concurrency} x {args.http_seconds} s ...", flush=True)
                report["sweeps"][engine] = sweep(server.url, frames, args.concurrency, args.http_seconds,
                                                 server.proc.pid)
            finally:
                server.stop()
        report["best_engine"] = max(report["sweeps"], key=lambda e: report["sweeps"][e]["knee"]["throughput_per_s"])
        # (a), (c) and the ratio use the service's default configuration: what a user runs
        load_engine = report["load_engine"] = DEFAULT_ENGINE if DEFAULT_ENGINE in report["sweeps"] else \
            report["best_engine"]
        server = Server(models_dir, {**ENGINES[load_engine], "GRASP_DEFAULT_MODEL": model})
        try:
            print(f"[{load_engine}] gRPC stream {args.stream_fps} FPS x {args.stream_seconds} s ...", flush=True)
            report["stream"] = stream_run(server.grpc_target, frames, args.stream_fps, args.stream_seconds, model,
                                          server.proc.pid)
            rate = OVERLOAD_FACTOR * report["sweeps"][load_engine]["knee"]["throughput_per_s"]
            print(f"[{load_engine}] overload {rate:.0f}/s x {args.overload_seconds} s ...", flush=True)
            report["overload"] = asyncio.run(open_loop(server.url, frames, rate, args.overload_seconds))
        finally:
            server.stop()
        if args.tls_dir:
            tls = Tls.from_folder(args.tls_dir)
            server = Server(models_dir, {**ENGINES[load_engine], "GRASP_DEFAULT_MODEL": model}, tls)
            try:
                print(f"[{load_engine}, TLS + token] HTTPS closed loop {args.concurrency} x {args.http_seconds} s "
                      "...", flush=True)
                report["https"] = sweep(server.url, frames, args.concurrency, args.http_seconds, server.proc.pid,
                                        tls)
                print(f"[{load_engine}, TLS + token] gRPC stream {args.stream_fps} FPS x {args.stream_seconds} s "
                      "...", flush=True)
                report["stream_tls"] = stream_run(server.grpc_target, frames, args.stream_fps, args.stream_seconds,
                                                  model, server.proc.pid, tls)
            finally:
                server.stop()
        if args.baseline_checkpoint:
            print(f"torch eager baseline x {args.baseline_seconds} s ...", flush=True)
            base = torch_baseline(args.baseline_checkpoint, frames, args.baseline_seconds)
            knee = report["sweeps"][load_engine]["knee"]
            base["service_throughput_ratio"] = round(knee["throughput_per_s"] / base["throughput_per_s"], 2)
            service_cpu = knee["server_cpu"]["cpu_ms_per_request"]
            if service_cpu:  # CPU per image: comparable even when other jobs share the machine
                base["cpu_per_image_ratio"] = round(base["cpu"]["cpu_ms_per_request"] / service_cpu, 2)
            report["baseline"] = base
        else:
            report["baseline"] = "skipped: pass --baseline-checkpoint CKPT (a grasp.models checkpoint)"
    return report


def summary(report: dict) -> str:
    lines = [f"models: {report['models']}"]
    sweeps = dict(report["sweeps"])
    if "https" in report:
        sweeps[f"{report['load_engine']}, HTTPS + token"] = report["https"]
    for engine, sw in sweeps.items():
        for r in sw["runs"]:
            lat = r["latency"]
            lines.append(f"[{engine}] c={r['concurrency']:>2}: {r['throughput_per_s']:6.1f}/s  p50 {lat.get('p50_ms')} "
                         f"p95 {lat.get('p95_ms')} p99 {lat.get('p99_ms')} ms (server p99 "
                         f"{r['server_latency'].get('p99_ms')} ms)  codes {r['codes']}  server CPU "
                         f"{r['server_cpu']['cpu_ms_per_request']} ms/req, client CPU "
                         f"{r['client_cpu']['cpu_ms_per_request']} ms/req")
        lines.append(f"[{engine}] knee at c={sw['knee']['concurrency']}: {sw['knee']['throughput_per_s']}/s")
    for name, key in (("stream", "stream"), ("stream TLS + token", "stream_tls")):
        if key not in report:
            continue
        s = report[key]
        lat = s["latency_from_intended_send"]
        lines.append(f"{name} {s['fps']} FPS x {s['seconds']} s: p50 {lat.get('p50_ms')} p99 {lat.get('p99_ms')} ms, "
                     f"dropped {s['dropped_by_server']}, missing {s['missing']}, errors {s['errors']}, server CPU "
                     f"{s['server_cpu']['cpu_ms_per_request']} ms/frame")
    o = report["overload"]
    lines.append(f"overload {o['offered_per_s']}/s: accepted {o['accepted_per_s']}/s p99 "
                 f"{o['accepted_latency_from_intended_send'].get('p99_ms')} ms; rejected p99 "
                 f"{o['rejected_latency_from_intended_send'].get('p99_ms')} ms; codes {o['codes']}; "
                 f"client send lag p99 {o['client_send_lag'].get('p99_ms')} ms, client CPU "
                 f"{o['client_cpu']['cpu_ms_per_request']} ms/req; server-side p99 accepted "
                 f"{o['server_accepted'].get('p99_ms')} ms, rejected {o['server_rejected'].get('p99_ms')} ms")
    b = report["baseline"]
    lines.append(f"baseline: {b}" if isinstance(b, str) else
                 f"baseline torch eager: {b['throughput_per_s']}/s p50 {b['latency']['p50_ms']} ms, CPU "
                 f"{b['cpu']['cpu_ms_per_request']} ms/image; service/baseline throughput "
                 f"{b['service_throughput_ratio']}x, CPU per image {b.get('cpu_per_image_ratio')}x less")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    report = run(args)
    report["machine"]["load_avg_at_end"] = os.getloadavg()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=2))
    print(summary(report))
    print(f"report: {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
