"""A soak under attack (issue 33): 80 % of the measured knee for an hour, slow and idle clients mixed in.

The service runs with ``ulimit -n`` at ``--file-limit`` (soft and hard).  After a closed-loop sweep
finds the HTTP knee (``bench.sweep``), the soak holds, for ``--duration-s``:

* one gRPC ``DetectStream`` at 40 FPS, and legitimate HTTP ``POST /grasps`` (640x480 JPEG) at the rest of
  ``--load`` x the knee (the stream's frames run on the same engine), open loop, latency from the intended send
  time; one request in :data:`NEW_CONNECTION_EVERY` on a new connection, the rest kept alive;
* after ``--quiet-s`` of quiet, one burst of ``--burst`` slow or idle connections from one client
  (127.0.0.2), then a wave every ``--wave-every-s`` of another kind (``attacks.KINDS``, in turn), each
  from its own process (``loadtest/attacks.py``), as a second machine would.

Every ``--window-s`` it records the legitimate clients' latency percentiles and errors, the stream's
frames, drops and errors, the server's RSS, open descriptors and CPU.  The report (JSON) has those
windows, each wave's summary (every connection closed within its deadline + 1 s?), the burst against
the quiet baseline, and the RSS / descriptor trends (least-squares slope per hour); the PNG shows them.

Usage (from any directory)::

    python loadtest/soak.py --duration-s 3600 --out results/soak/soak.json
    python loadtest/soak.py --duration-s 120 --quiet-s 20 --wave-every-s 30 --out runs/soak/quick.json
"""

from __future__ import annotations

import argparse
import asyncio
import json
import sys
import threading
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import grpc
import numpy as np
import rawhttp
from attacks import KINDS
from bench import JPEG, REPO, Server, camera_frames, cpu_seconds, percentiles, sweep
from load import machine
from reports import report_args

from grasp_rpc.v1 import grasp_pb2, grasp_pb2_grpc

ATTACKS = Path(__file__).resolve().parent / "attacks.py"
ATTACKER = "127.0.0.2"
STREAM_FPS = 40.0
NEW_CONNECTION_EVERY = 4
KEEPALIVE_CONNECTIONS = 64
KNEE_LEVELS = [1, 2, 4, 8]
KNEE_SECONDS = 8.0
SAMPLE_S = 1.0
REQUEST_TIMEOUT_S = 30.0
WAVE_SIZE = 1500  # more than the HTTP budget at ulimit -n 1024, so the flood is shed
GRPC_WAVE_SIZE = 300  # more than grpc_max_connections
DEFAULT_DEADLINE_S = 10.0  # the service's header_timeout_s / body_timeout_s defaults
BURST_KINDS = ("idle", "slow_headers")
TRICKLE_S = 2.0  # a slow client's byte every this long: inside the deadlines, so only they close it


@dataclass
class Records:
    """What the clients saw: (intended send time, latency s or None, outcome) per request or frame."""

    http: list[tuple[float, float | None, str]] = field(default_factory=list)
    stream: list[tuple[float, float | None, str]] = field(default_factory=list)
    samples: list[dict] = field(default_factory=list)
    waves: list[dict] = field(default_factory=list)


def _rss_bytes(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) * 1024
    return 0


def _fds(pid: int) -> int:
    return len(list(Path(f"/proc/{pid}/fd").iterdir()))


async def http_load(url: str, frames: list[bytes], rate: float, start: float, end: float, rec: Records) -> None:
    """Open-loop POSTs at ``rate`` from ``start`` to ``end`` (``time.monotonic()``)."""
    kept = rawhttp.Client(url, KEEPALIVE_CONNECTIONS)
    fresh = rawhttp.Client(url, KEEPALIVE_CONNECTIONS, headers={"Connection": "close"})
    tasks: set[asyncio.Task] = set()

    async def one(i: int, intended: float) -> None:
        client = fresh if i % NEW_CONNECTION_EVERY == 0 else kept
        try:
            r = await client.post("/grasps", frames[i % len(frames)], JPEG, timeout_s=REQUEST_TIMEOUT_S)
            rec.http.append((intended, time.monotonic() - intended, str(r.status)))
        except (OSError, TimeoutError, rawhttp.ProtocolError) as e:
            rec.http.append((intended, None, type(e).__name__))

    i = 0
    while (intended := start + i / rate) < end:
        await asyncio.sleep(max(0.0, intended - time.monotonic()))
        task = asyncio.create_task(one(i, intended))
        tasks.add(task)
        task.add_done_callback(tasks.discard)
        i += 1
    await asyncio.gather(*tasks)
    await kept.aclose()
    await fresh.aclose()


def stream_load(target: str, frames: list[bytes], start: float, end: float, rec: Records) -> None:
    """One DetectStream at :data:`STREAM_FPS`, each result timed from its frame's intended send time."""
    n = int((end - start) * STREAM_FPS)
    intended = [start + k / STREAM_FPS for k in range(n)]

    def gen():
        for k in range(n):
            time.sleep(max(0.0, intended[k] - time.monotonic()))
            yield grasp_pb2.Frame(frame_id=k, image=frames[k % len(frames)])

    seen: set[int] = set()
    try:
        with grpc.insecure_channel(target) as channel:
            for r in grasp_pb2_grpc.GraspDetectorStub(channel).DetectStream(gen()):
                seen.add(r.frame_id)
                outcome = r.error.code if r.HasField("error") else "ok"
                rec.stream.append((intended[r.frame_id], time.monotonic() - intended[r.frame_id], outcome))
    except grpc.RpcError as e:
        rec.stream.append((time.monotonic(), None, f"stream_{e.code().name}"))
    for k in range(n):  # frames without a result: dropped for a newer one (the latest-frame policy)
        if k not in seen:
            rec.stream.append((intended[k], None, "dropped"))


def sampler(pid: int, stop: threading.Event, rec: Records) -> None:
    while not stop.is_set():
        rec.samples.append({"t": time.monotonic(), "rss_bytes": _rss_bytes(pid), "fds": _fds(pid),
                            "cpu_s": cpu_seconds(pid)})
        stop.wait(SAMPLE_S)


async def wave(kind: str, n: int, port: int, at: float, deadline_s: float, rec: Records) -> None:
    """One attack wave from its own process, started at ``at``."""
    await asyncio.sleep(max(0.0, at - time.monotonic()))
    started = time.monotonic()
    proc = await asyncio.create_subprocess_exec(
        sys.executable, str(ATTACKS), "--kind", kind, "--n", str(n), "--port", str(port), "--source", ATTACKER,
        "--rate", "1000", "--trickle-s", str(TRICKLE_S), "--hold-s", str(deadline_s + 10),
        "--deadline-s", str(deadline_s),
        stdout=asyncio.subprocess.PIPE)
    out, _ = await proc.communicate()
    summary = json.loads(out.decode()) if out else {"kind": kind, "error": f"attacker exited {proc.returncode}"}
    rec.waves.append({**summary, "start": started, "end": time.monotonic()})


def schedule(args: argparse.Namespace, t0: float) -> list[tuple[str, int, float]]:
    """(kind, connections, start time) of the burst and the waves after it."""
    out = [(kind, args.burst // len(BURST_KINDS), t0 + args.quiet_s) for kind in BURST_KINDS]
    kinds = KINDS  # every kind loadtest/attacks.py knows, in turn
    at, k = t0 + args.quiet_s + args.wave_every_s, 0
    while at + DEFAULT_DEADLINE_S < t0 + args.duration_s:
        kind = kinds[k % len(kinds)]
        out.append((kind, GRPC_WAVE_SIZE if kind == "grpc_silent" else WAVE_SIZE, at))
        at += args.wave_every_s
        k += 1
    return out


def _in(records: list, a: float, b: float) -> list:
    return [r for r in records if a <= r[0] < b]


def _summary(records: list) -> dict:
    outcomes = Counter(r[2] for r in records)
    lat = [r[1] for r in records if r[1] is not None and r[2] in ("200", "ok")]
    return {"n": len(records), "outcomes": dict(outcomes), "latency": percentiles(lat)}


def windows(rec: Records, t0: float, end: float, width: float) -> list[dict]:
    out = []
    for a in np.arange(t0, end, width):
        b = a + width
        s = [x for x in rec.samples if a <= x["t"] < b]
        attacking = [w["kind"] for w in rec.waves if w["start"] < b and w["end"] > a]
        out.append({"t_s": round(a - t0, 1), "http": _summary(_in(rec.http, a, b)),
                    "stream": _summary(_in(rec.stream, a, b)), "attack": attacking,
                    "rss_mib": round(s[-1]["rss_bytes"] / 2**20, 1) if s else None,
                    "fds": s[-1]["fds"] if s else None,
                    "server_cpu_pct": round(100 * (s[-1]["cpu_s"] - s[0]["cpu_s"]) / (s[-1]["t"] - s[0]["t"]), 1)
                    if len(s) > 1 else None})
    return out


def trend_per_hour(samples: list[dict], key: str, after: float) -> float | None:
    pts = [(x["t"], x[key]) for x in samples if x["t"] >= after]
    if len(pts) < 2:
        return None
    t, v = np.array(pts, dtype=float).T
    return float(np.polyfit(t, v, 1)[0] * 3600)


def analyse(rec: Records, args: argparse.Namespace, t0: float, end: float, knee: float, rate: float) -> dict:
    burst_start = t0 + args.quiet_s
    burst_waves = [w for w in rec.waves if w["start"] <= burst_start + 1]
    burst_end = max((w["end"] for w in burst_waves), default=burst_start)
    quiet = _summary(_in(rec.http, t0, burst_start))
    during = _summary(_in(rec.http, burst_start, burst_end))
    soak_start = burst_end
    errors_outside = {k: v for k, v in _summary(_in(rec.http, t0, end))["outcomes"].items() if k != "200"}
    stream_all = _summary(_in(rec.stream, t0, end))
    ratio = (during["latency"].get("p99_ms", 0) / quiet["latency"]["p99_ms"]
             if quiet["latency"].get("p99_ms") else None)
    return {
        "knee_throughput_per_s": knee, "offered_per_s": round(rate, 1),
        "quiet": quiet, "burst": {"waves": burst_waves, "http": during,
                                   "p99_ratio_to_quiet": round(ratio, 2) if ratio else None,
                                   "stream": _summary(_in(rec.stream, burst_start, burst_end))},
        "legit_http_errors": errors_outside,
        "stream": stream_all,
        "waves_all_closed_within_deadline_plus_1s": all(
            w.get("closed_within_deadline_plus_slack") == w.get("connected") for w in rec.waves),
        "rss_trend_mib_per_hour": _round(trend_per_hour(rec.samples, "rss_bytes", soak_start), 2**20),
        "fds_trend_per_hour": _round(trend_per_hour(rec.samples, "fds", soak_start), 1),
        "rss_mib_first_last": [round(rec.samples[0]["rss_bytes"] / 2**20, 1),
                               round(rec.samples[-1]["rss_bytes"] / 2**20, 1)],
    }


def _round(v: float | None, unit: float) -> float | None:
    return None if v is None else round(v / unit, 2)


def plot(report: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    w = report["windows"]
    t = [x["t_s"] / 60 for x in w]
    fig, ax = plt.subplots(3, 1, figsize=(11, 9), sharex=True)
    for key, style in (("p50_ms", "-"), ("p99_ms", "-"), ("max_ms", ":")):
        ax[0].plot(t, [x["http"]["latency"].get(key) for x in w], style, label=f"HTTP {key[:-3]}")
    ax[0].plot(t, [x["stream"]["latency"].get("p99_ms") for x in w], "--", label="gRPC stream p99")
    ax[0].set_ylabel("latency from intended send (ms)")
    ax[0].set_yscale("log")
    ax[0].legend(loc="upper right", fontsize=8)
    ax[1].plot(t, [x["rss_mib"] for x in w], label="RSS (MiB)")
    ax2 = ax[1].twinx()
    ax2.plot(t, [x["fds"] for x in w], color="tab:orange", label="open descriptors")
    ax[1].set_ylabel("RSS (MiB)")
    ax2.set_ylabel("open descriptors", color="tab:orange")
    errs = [sum(v for k, v in x["http"]["outcomes"].items() if k != "200") for x in w]
    drops = [x["stream"]["outcomes"].get("dropped", 0) for x in w]
    ax[2].bar(t, errs, width=0.4, label="HTTP errors (legitimate clients)")
    ax[2].plot(t, drops, "k.", label="stream frames dropped for a newer one")
    ax[2].set_ylabel("count per window")
    ax[2].set_xlabel("minutes")
    ax[2].legend(loc="upper right", fontsize=8)
    for a in ax:
        for x in w:
            if x["attack"]:
                a.axvspan(x["t_s"] / 60, (x["t_s"] + report["args"]["window_s_float"]) / 60, color="red", alpha=0.08)
    fig.suptitle(f"soak: {report['analysis']['offered_per_s']} req/s + {STREAM_FPS:g} FPS stream "
                 f"({report['args']['load']} x the knee), ulimit -n "
                 f"{report['args']['file_limit']}; red: attack waves")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--models", type=Path, default=REPO / "models")
    p.add_argument("--duration-s", type=float, default=3600.0)
    p.add_argument("--quiet-s", type=float, default=120.0, help="quiet baseline before the burst")
    p.add_argument("--burst", type=int, default=5000, help="slow/idle connections in the burst (one client)")
    p.add_argument("--wave-every-s", type=float, default=120.0)
    p.add_argument("--window-s", type=float, default=30.0)
    p.add_argument("--load", type=float, default=0.8, help="offered load (HTTP + the stream's frames) as a fraction "
                   "of the HTTP knee")
    p.add_argument("--rate", type=float, help="offered HTTP requests/s (skips the knee sweep)")
    p.add_argument("--file-limit", type=int, default=1024)
    p.add_argument("--out", type=Path, default=REPO / "runs" / "soak" / "soak.json")
    return p.parse_args(argv)


async def soak(args: argparse.Namespace, server: Server, frames: list[bytes], rate: float,
               rec: Records) -> tuple[float, float]:
    t0 = time.monotonic() + 1.0
    end = t0 + args.duration_s
    port = int(server.url.rsplit(":", 1)[1])
    grpc_port = int(server.grpc_target.rsplit(":", 1)[1])
    stop = threading.Event()
    threads = [threading.Thread(target=sampler, args=(server.proc.pid, stop, rec), daemon=True),
               threading.Thread(target=stream_load, args=(server.grpc_target, frames, t0, end, rec), daemon=True)]
    for th in threads:
        th.start()
    waves = [wave(kind, n, grpc_port if kind == "grpc_silent" else port, at, DEFAULT_DEADLINE_S, rec)
             for kind, n, at in schedule(args, t0)]
    await asyncio.gather(http_load(server.url, frames, rate, t0, end, rec), *waves)
    threads[1].join(REQUEST_TIMEOUT_S)
    stop.set()
    threads[0].join()
    return t0, end


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    frames = camera_frames()
    server = Server(args.models, {}, file_limit=args.file_limit)
    try:
        knee = rate = args.rate
        if rate is None:
            print(f"finding the knee ({KNEE_LEVELS}, {KNEE_SECONDS:g} s each) ...", flush=True)
            knee = sweep(server.url, frames, KNEE_LEVELS, KNEE_SECONDS, server.proc.pid)["knee"]["throughput_per_s"]
            rate = max(1.0, args.load * knee - STREAM_FPS)  # the stream's frames are load on the same engine
        print(f"soak: {rate:.1f} req/s + {STREAM_FPS:g} FPS for {args.duration_s:g} s", flush=True)
        rec = Records()
        t0, end = asyncio.run(soak(args, server, frames, rate, rec))
    finally:
        server.stop()
    report = {"args": {**report_args(args), "window_s_float": args.window_s}, "machine": machine(),
              "service_log_tail": server.log[-20:], "analysis": analyse(rec, args, t0, end, knee, rate),
              "waves": rec.waves, "windows": windows(rec, t0, end, args.window_s)}
    for w in report["waves"]:
        w["start_s"], w["end_s"] = round(w.pop("start") - t0, 1), round(w.pop("end") - t0, 1)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=1))
    plot(report, args.out.with_suffix(".png"))
    a = report["analysis"]
    print(json.dumps({k: a[k] for k in ("offered_per_s", "legit_http_errors", "waves_all_closed_within_deadline_"
                                        "plus_1s", "rss_trend_mib_per_hour", "fds_trend_per_hour")}))
    print(f"quiet p99 {a['quiet']['latency'].get('p99_ms')} ms, burst p99 {a['burst']['http']['latency'].get('p99_ms')}"
          f" ms (x{a['burst']['p99_ratio_to_quiet']}); stream {a['stream']['outcomes']}")
    print(f"report: {args.out}  plot: {args.out.with_suffix('.png')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
