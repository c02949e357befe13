"""Where a grasp net's time goes: onnxruntime's own profiler over repeated single-image runs, the kernel time
summed per module of the network (trunk blocks, neck, heads, the decoding) and per operator.

    python -m loadtest.onnx_profile models/multigrasp-v4.onnx [--runs 100] [--threads 1]
        [--out results/bench/profile-multigrasp-v4.json]

The shares say what a cheaper net has to cut: a module's share of the kernel time is the most its removal saves.
"""

from __future__ import annotations

import argparse
import collections
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from grasp.onnx_contract import INPUT_NAME
from loadtest.reports import report_args

WARMUP_RUNS = 5
MODULE_DEPTH = 4  # "/model/trunk/trunk.1/_blocks.3/..." -> "model/trunk/trunk.1/_blocks.3"
KERNEL_SUFFIX = "_kernel_time"
TOP = 20


def module_of(node_name: str) -> str:
    """A profiled node's module path, cut to MODULE_DEPTH; nodes outside the modules (layout reorders, the
    decoding) keep their own name."""
    name = node_name.removesuffix(KERNEL_SUFFIX)
    parts = name.strip("/").split("/")
    return "/".join(parts[:MODULE_DEPTH]) if len(parts) > 1 else "(outside modules) " + name


def profile(model: Path, runs: int, threads: int) -> dict:
    """Mean wall time per image and the kernel-time shares per module and per operator."""
    import onnxruntime as ort

    with tempfile.TemporaryDirectory() as tmp:
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = threads
        opts.enable_profiling = True
        opts.profile_file_prefix = str(Path(tmp) / "ort")
        session = ort.InferenceSession(str(model), opts, providers=["CPUExecutionProvider"])
        size = int(session.get_inputs()[0].shape[-1])
        image = np.random.default_rng(0).uniform(0, 255, (1, 3, size, size)).astype(np.float32)
        for _ in range(WARMUP_RUNS):
            session.run(None, {INPUT_NAME: image})
        t0 = time.perf_counter()
        for _ in range(runs):
            session.run(None, {INPUT_NAME: image})
        wall = (time.perf_counter() - t0) / runs
        events = json.loads(Path(session.end_profiling()).read_text())
    by_module: collections.Counter[str] = collections.Counter()
    by_op: collections.Counter[str] = collections.Counter()
    for e in events:
        if e.get("cat") == "Node" and e["name"].endswith(KERNEL_SUFFIX):
            by_module[module_of(e["name"])] += e["dur"]
            by_op[e.get("args", {}).get("op_name", "?")] += e["dur"]
    total = sum(by_module.values()) or 1

    def shares(counter: collections.Counter[str]) -> dict[str, float]:
        return {k: round(v / total, 4) for k, v in counter.most_common()}

    return {"ms_per_image": round(1000 * wall, 3), "images_per_s": round(1 / wall, 1),
            "module_share": shares(by_module), "op_share": shares(by_op)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("model", type=Path)
    ap.add_argument("--runs", type=int, default=100)
    ap.add_argument("--threads", type=int, default=1, help="onnxruntime intra-op threads (the service's: 1)")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)
    if not args.model.is_file():
        print(f"no model at {args.model}", file=sys.stderr)
        return 2
    result = {"what": "onnxruntime kernel time per module, single images", "args": report_args(args),
              **profile(args.model, args.runs, args.threads)}
    print(f"{args.model}: {result['ms_per_image']} ms per image ({result['images_per_s']} img/s, "
          f"{args.threads} thread)")
    for name, share in list(result["module_share"].items())[:TOP]:
        print(f"  {100 * share:5.1f} %  {name}")
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(result, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
