"""Validation experiment (not shipped): smooth a multi-grasp model's score map before ranking its grasps.

Each cell's score logit moves toward the mean of its 3 x 3 neighbourhood (same anchor) by ``lambda``, as GG-CNN
smooths its quality map, so that a grasp whose neighbours also score well ranks higher.  Executes the top grasp
for each lambda on the same validation scenes (objects 800-899) and prints single-object and clutter attempt
success; ``lambda`` 0 is the model itself.

Usage: python scripts/smoothing_sweep.py MODEL.onnx OUT [--seed 100] [--lambdas 0 0.25 0.5 1]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from grasp.framing import frame_to_input
from grasp.onnx_contract import INPUT_NAME, OUTPUT_NAMES
from grasp.postprocess import rank_grasps
from sim.camera import frame_scale
from sim.evaluate import validation_sweep
from sim.planners import OnnxModel
from sim.scene import Observation

EPS = 1e-6  # scores clipped away from 0 and 1 before the logit


class Smoothed:
    """The top grasp after smoothing the score-logit map (NA, H, W) over 3 x 3 cells by ``lam``."""

    def __init__(self, model: OnnxModel, lam: float) -> None:
        self.model, self.lam, self.name = model, lam, f"smooth-{lam:g}"
        self.anchors = len(json.loads(model.metadata["anchors"]))

    def plan(self, obs: Observation, rng: np.random.Generator) -> np.ndarray | None:
        m = self.model
        net, framing = frame_to_input(obs.rgb, m.input_size, scale=frame_scale(m.object_scale))
        x = np.ascontiguousarray(net.transpose(2, 0, 1)[None].astype(np.float32))
        rects, scores = m.session.run(list(OUTPUT_NAMES), {INPUT_NAME: x})
        s = np.clip(scores[0].astype(np.float64), EPS, 1 - EPS)
        side = int(round((s.size / self.anchors) ** 0.5))
        logit = np.log(s / (1 - s)).reshape(self.anchors, side, side)
        padded = np.pad(logit, ((0, 0), (1, 1), (1, 1)), mode="edge")
        pooled = sum(padded[:, i:i + side, j:j + side] for i in range(3) for j in range(3)) / 9
        smoothed = 1 / (1 + np.exp(-(logit + self.lam * (pooled - logit)).reshape(-1)))
        ranked = rank_grasps(rects[0], smoothed, top_k=1)
        return framing.to_frame(ranked.rects)[0] if len(ranked.rects) else None


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("model", type=Path)
    ap.add_argument("out", type=Path)
    ap.add_argument("--seed", type=int, default=100)
    ap.add_argument("--lambdas", type=float, nargs="+", default=[0.0, 0.25, 0.5, 1.0])
    args = ap.parse_args()
    model = OnnxModel(args.model)
    planners = [Smoothed(model, lam) for lam in args.lambdas]
    rows = validation_sweep(planners, args.out, args.seed)
    report = {"model": str(args.model), "seed": args.seed, "rows": rows}
    (args.out / "sweep.json").write_text(json.dumps(report, indent=1))
    print(json.dumps(rows))


if __name__ == "__main__":
    main()
