"""Generation speed of ``sim generate`` per engine and worker count, side by side (not a test).

Every configuration generates the *same* scenes (same settings and seed, a
fresh output folder each time), in rounds whose order rotates, so that load
from other processes hits every configuration alike; the report gives each
configuration's median trials/s over the rounds, its CPU seconds per trial
(``summary.json``'s ``cpu_seconds_per_trial``) and the load average around
the run.  A configuration is ``ENGINE:WORKERS``: ``local:1`` (one process, no
pool), ``local:2`` (two spawned processes), ``ray:2`` (a local Ray instance with
2 CPUs, started once before the rounds; its start time is reported apart).

Usage: nice -n 19 python loadtest/bench_sim_generate.py [--configs local:1,local:2] [--rounds 3]
       [--scenes 16] [--min-objects 1] [--max-objects 1] [--out runs/bench-sim-generate.json]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time
from pathlib import Path

from sim.generate import GenerateConfig, generate


def _parse_configs(text: str) -> list[tuple[str, int]]:
    out = []
    for part in filter(None, (p.strip() for p in text.split(","))):
        engine, _, workers = part.partition(":")
        out.append((engine, int(workers or 1)))
    return out


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--configs", default="local:1,local:2", help="comma-separated ENGINE:WORKERS")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--scenes", type=int, default=16)
    ap.add_argument("--min-objects", type=int, default=1)
    ap.add_argument("--max-objects", type=int, default=1)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--out", type=Path, default=Path("runs/bench-sim-generate.json"))
    args = ap.parse_args(argv)
    configs = _parse_configs(args.configs)
    cfg = GenerateConfig(scenes=args.scenes, min_objects=args.min_objects, max_objects=args.max_objects,
                         seed=args.seed)
    report: dict = {"settings": vars(args) | {"out": str(args.out)}, "cpu_count": os.cpu_count(),
                    "load_average_before": os.getloadavg(), "runs": []}
    ray_slots = max((w for e, w in configs if e == "ray"), default=0)
    if ray_slots:
        import ray

        t0 = time.perf_counter()
        ray.init(num_cpus=ray_slots, log_to_driver=False, include_dashboard=False)
        report["ray_start_seconds"] = time.perf_counter() - t0
    try:
        for r in range(args.rounds):
            for engine, workers in configs[r % len(configs):] + configs[: r % len(configs)]:
                with tempfile.TemporaryDirectory(prefix="bench-sim-") as tmp:
                    run = generate(cfg, tmp, workers=workers, progress=False, engine=engine)["this_run"]
                report["runs"].append({"round": r, "config": f"{engine}:{workers}", **run})
                print(f"round {r} {engine}:{workers}: {run['trials']} trials in {run['wall_seconds']:.1f} s = "
                      f"{run['trials_per_second']:.1f} trials/s, {run['cpu_seconds_per_trial']:.3f} CPU s/trial",
                      flush=True)
    finally:
        if ray_slots:
            ray.shutdown()
    report["load_average_after"] = os.getloadavg()
    report["median"] = {}
    for engine, workers in configs:
        name = f"{engine}:{workers}"
        runs = [x for x in report["runs"] if x["config"] == name]
        report["median"][name] = {
            "trials_per_second": statistics.median(x["trials_per_second"] for x in runs),
            "cpu_seconds_per_trial": statistics.median(x["cpu_seconds_per_trial"] for x in runs),
            "wall_seconds": statistics.median(x["wall_seconds"] for x in runs),
            "trials": runs[0]["trials"],
        }
    base = report["median"][f"{configs[0][0]}:{configs[0][1]}"]["trials_per_second"]
    for name, m in report["median"].items():
        m["speedup_vs_first"] = m["trials_per_second"] / base
        print(f"median {name}: {m['trials_per_second']:.1f} trials/s (x{m['speedup_vs_first']:.2f}), "
              f"{m['cpu_seconds_per_trial']:.3f} CPU s/trial")
    print(f"load average before {report['load_average_before']}, after {report['load_average_after']}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=1))
    print(args.out)
    return report


if __name__ == "__main__":
    main()
