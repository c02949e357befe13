"""The service of two checkouts side by side: the same closed-loop sweep and 40 FPS stream, rounds interleaved.

For "this change keeps the defaults' throughput": ``--base`` is a checkout of the commit before (``git
worktree add /tmp/base HEAD~1``), the other is this one; both serve the same ``--models`` with their
default settings.  Each round starts one service, measures it (``bench.closed_loop`` at each
``--concurrency``, then ``bench.stream_run``), stops it, then the other; the report holds every round and
the medians, and prints new / base ratios.  Rounds alternate which goes first, so a drift of the machine
falls on both.

Usage::

    python loadtest/ab.py --base /tmp/base --rounds 3 --out results/bench/ab-connections.json
"""

from __future__ import annotations

import argparse
import asyncio
import json
import statistics
from pathlib import Path

from bench import REPO, Server, camera_frames, closed_loop, stream_run
from load import machine
from reports import report_args

STREAM_FPS = 40.0


def measure(code: Path, models: Path, frames: list[bytes], levels: list[int], seconds: float) -> dict:
    server = Server(models, {}, code=code)
    try:
        http = {c: asyncio.run(closed_loop(server.url, frames, c, seconds, server.proc.pid)) for c in levels}
        stream = stream_run(server.grpc_target, frames, STREAM_FPS, seconds, "", server.proc.pid)
    finally:
        server.stop()
    return {"throughput_per_s": {c: r["throughput_per_s"] for c, r in http.items()},
            "p99_ms": {c: r["latency"].get("p99_ms") for c, r in http.items()},
            "stream_p99_ms": stream["latency_from_intended_send"].get("p99_ms"),
            "stream_dropped": stream["dropped_by_server"], "stream_errors": stream["errors"]}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--base", type=Path, required=True, help="checkout to compare against (its service package)")
    p.add_argument("--models", type=Path, default=REPO / "models")
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--concurrency", default="2,8")
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--out", type=Path, default=REPO / "runs" / "bench" / "ab.json")
    args = p.parse_args(argv)
    levels = [int(c) for c in args.concurrency.split(",")]
    frames = camera_frames()
    trees = {"base": args.base.resolve(), "new": REPO}
    rounds: dict[str, list[dict]] = {"base": [], "new": []}
    for k in range(args.rounds):
        for name in (("base", "new") if k % 2 == 0 else ("new", "base")):
            rounds[name].append(measure(trees[name], args.models, frames, levels, args.seconds))
            print(name, json.dumps(rounds[name][-1]), flush=True)
    medians = {name: {"throughput_per_s": {c: statistics.median(r["throughput_per_s"][c] for r in rs) for c in levels},
                      "p99_ms": {c: statistics.median(r["p99_ms"][c] for r in rs) for c in levels},
                      "stream_p99_ms": statistics.median(r["stream_p99_ms"] for r in rs)}
               for name, rs in rounds.items()}
    ratios = {f"throughput_c{c}": round(medians["new"]["throughput_per_s"][c] / medians["base"]["throughput_per_s"][c],
                                        3) for c in levels}
    ratios["stream_p99"] = round(medians["new"]["stream_p99_ms"] / medians["base"]["stream_p99_ms"], 3)
    report = {"args": report_args(args), "machine": machine(), "rounds": rounds, "medians": medians,
              "new_over_base": ratios}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=1))
    print(json.dumps({"medians": medians, "new_over_base": ratios}))
    print(f"report: {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
