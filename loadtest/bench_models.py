"""Benchmark the exported networks with onnxruntime on this machine (not a test).

For each ONNX model: parameters and GFLOPs per image (from its checkpoint config),
and images/s in three execution plans, measured side by side in one run:

* ``1x1``: one session, one intra-op thread, batch 1;
* ``parallel``: one single-thread session per core, each driven by its own thread, batch 1
  (``InferenceSession.run`` releases the GIL);
* ``batch8``: one session with one thread per core, batch 8.

The tool detector (``objdet``) is measured too. A net exported with ``--symmetries`` (``multigrasp-avg``, the
detector) runs its graph once per symmetry.

Usage: python loadtest/bench_models.py [--models DIR|FILE.onnx ...] [--seconds 10] [--out report.json]
(several ``--models``, e.g. the shipped folder and an older model file, are measured interleaved:
every repeat runs every model and plan once, so machine noise hits them alike and ratios hold.)
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import threading
import time
from pathlib import Path

import numpy as np
import onnxruntime as ort

from grasp.onnx_contract import SYMMETRIES_KEY, open_session

REPO = Path(__file__).resolve().parents[1]
BATCH = 8
BENCHED = ("multigrasp", "singlegrasp", "objdet")  # model_name metadata of the files measured (+ "-avg" variants)
REPEATS = 3


def _session(path: Path, threads: int) -> ort.InferenceSession:
    """The service's session options (grasp.onnx_contract.open_session: spinning off) on the CPU."""
    return open_session(path, intra_op_threads=threads)


def _throughput(sessions: list[ort.InferenceSession], batch: int, size: int, seconds: float) -> float:
    x = np.random.default_rng(0).uniform(0, 255, (batch, 3, size, size)).astype(np.float32)
    for s in sessions:
        s.run(None, {"image": x})
    counts = [0] * len(sessions)
    stop = time.perf_counter() + seconds

    def worker(i: int) -> None:
        while time.perf_counter() < stop:
            sessions[i].run(None, {"image": x})
            counts[i] += batch

    threads = [threading.Thread(target=worker, args=(i,)) for i in range(len(sessions))]
    t0 = time.perf_counter()
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    return sum(counts) / (time.perf_counter() - t0)


def _arch(meta: dict[str, str]) -> str:
    """The network a file holds: its model_name without a variant ("multigrasp-avg" -> "multigrasp")."""
    return meta.get("model_name", "").partition("-")[0]


def _complexity(meta: dict[str, str]) -> dict[str, float]:
    """Parameters and GFLOPs per image; a net averaged over input symmetries runs once per symmetry."""
    try:
        from grasp.models import build_model
        from grasp.models.complexity import count_macs, count_params
    except ImportError:  # torch not installed: skip the counts
        return {}
    config, arch = json.loads(meta["config"]), _arch(meta)
    model = build_model(arch, config)  # a grasp net or the detector (grasp.models.ARCHS)
    views = len(json.loads(meta.get(SYMMETRIES_KEY, '[""]')))
    gflops = 2 * count_macs(model, int(meta["input_size"])) / 1e9 * views
    return {"params_M": count_params(model) / 1e6, "gflops": gflops}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--models", type=Path, nargs="+", default=[REPO / "models"], help="folders or .onnx files")
    ap.add_argument("--seconds", type=float, default=5.0, help="per measurement")
    ap.add_argument("--out", type=Path, default=REPO / "results" / "bench" / "bench-models.json")
    args = ap.parse_args()
    cores = os.cpu_count() or 1
    report = {"cpu_count": cores, "onnxruntime": ort.__version__, "repeats": REPEATS, "models": {}}
    files = [f for m in args.models for f in (sorted(m.glob("*.onnx")) if m.is_dir() else [m])]
    models: dict[str, tuple[Path, dict[str, str]]] = {}
    for path in files:
        meta = dict(_session(path, 1).get_modelmeta().custom_metadata_map)
        if _arch(meta) in BENCHED:
            key = f"{meta['model_name']} v{meta.get('model_version')}"
            models[f"{key} ({path.name})" if key in models else key] = (path, meta)  # never overwrite one
    plans = {
        "1x1": lambda p: ([_session(p, 1)], 1),
        "parallel": lambda p: ([_session(p, 1) for _ in range(cores)], 1),
        f"batch{BATCH}": lambda p: ([_session(p, cores)], BATCH),
    }
    runs = {key: {k: [] for k in plans} for key in models}
    for _ in range(REPEATS):  # interleave models and plans so machine noise hits them alike
        for key, (path, meta) in models.items():
            for name, make in plans.items():
                sessions, batch = make(path)
                runs[key][name].append(_throughput(sessions, batch, int(meta.get("input_size", 224)), args.seconds))
    for key, (path, meta) in models.items():
        entry = {"file": str(path.resolve().relative_to(REPO)) if path.resolve().is_relative_to(REPO) else str(path),
                 "version": meta.get("model_version"), **_complexity(meta),
                 "images_per_s": {k: round(statistics.median(v), 1) for k, v in runs[key].items()},
                 "runs": {k: [round(x, 1) for x in v] for k, v in runs[key].items()}}
        report["models"][key] = entry
        print(f"{key:<16} " + "  ".join(f"{k} {v:7.1f} img/s" for k, v in entry["images_per_s"].items())
              + (f"  ({entry['params_M']:.2f} M params, {entry['gflops']:.2f} GFLOPs)" if "gflops" in entry else ""))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=2))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
