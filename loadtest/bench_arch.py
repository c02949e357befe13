"""Multi-grasp architecture variants: params, GFLOPs and onnxruntime images/s (not a test).

Exports each variant untrained (speed does not depend on the weights) and measures single-thread
onnxruntime throughput at batch 1, the variants interleaved over several rounds so machine noise
hits them alike; prints a table and writes a JSON report.  Needs torch (the ``train`` extra).

Usage: python loadtest/bench_arch.py [--seconds 3] [--rounds 3] [--out report.json]
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np
import onnxruntime as ort
import torch

from grasp.models.complexity import count_macs, count_params
from grasp.models.multigrasp import MultiGraspConfig, MultiGraspNet

REPO = Path(__file__).resolve().parents[1]
ANCHORS = [[30.0, 18.0, a] for a in np.linspace(-1.3, 1.3, 6)]

VARIANTS: dict[str, dict] = {
    "shipped": {},
    "wider stem (24)": {"stem_width": 24},
    "deeper (1,2,3)": {"res_blocks": (1, 2, 3)},
    "wider (48,96,192)": {"widths": (48, 96, 192)},
    "stride 32 (7x7 grid)": {"widths": (32, 64, 128, 128), "res_blocks": (1, 2, 2, 1)},
    "expand 4": {"expand": 4},
}



def _export(cfg: MultiGraspConfig, path: Path) -> None:
    net = MultiGraspNet(cfg).eval()

    class Wrap(torch.nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.net = net

        def forward(self, x):
            return self.net.predict(x)

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.onnx.export(Wrap(), (torch.zeros(1, 3, cfg.input_size, cfg.input_size),), str(path),
                          input_names=["image"], output_names=["rects", "scores"], opset_version=17, dynamo=False)


def _rate(session: ort.InferenceSession, x: np.ndarray, seconds: float) -> float:
    session.run(None, {"image": x})
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        session.run(None, {"image": x})
        n += 1
    return n / (time.perf_counter() - t0)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=3.0)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--out", type=Path, default=REPO / "results" / "bench" / "bench-arch.json")
    args = ap.parse_args()
    so = ort.SessionOptions()
    so.intra_op_num_threads = 1
    so.inter_op_num_threads = 1
    x = np.random.default_rng(0).uniform(0, 255, (1, 3, 224, 224)).astype(np.float32)
    rows, sessions = {}, {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, over in VARIANTS.items():
            cfg = MultiGraspConfig(anchors=ANCHORS, **over)
            path = Path(tmp) / f"{len(sessions)}.onnx"
            _export(cfg, path)
            sessions[name] = ort.InferenceSession(str(path), so, providers=["CPUExecutionProvider"])
            net = MultiGraspNet(cfg)
            rows[name] = {"config": {k: list(v) if isinstance(v, tuple) else v for k, v in over.items()},
                          "params_M": round(count_params(net) / 1e6, 3),
                          "gflops": round(2 * count_macs(net, 224) / 1e9, 3), "runs": []}
        for _ in range(args.rounds):
            for name, s in sessions.items():
                rows[name]["runs"].append(_rate(s, x, args.seconds))
    print(f"{'variant':<24} {'params M':>9} {'GFLOPs':>7} {'img/s (1 thread)':>17}")
    for name, r in rows.items():
        r["images_per_s"] = round(statistics.median(r["runs"]), 1)
        r["runs"] = [round(v, 1) for v in r["runs"]]
        print(f"{name:<24} {r['params_M']:>9.3f} {r['gflops']:>7.3f} {r['images_per_s']:>17.1f}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(rows, indent=2))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
