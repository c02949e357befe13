"""Choose a multi-grasp model's opening scale on validation trials (objects 800-899, never the held-out 900-999).

Executes the model's top grasp with its width times each K on the same single-object and clutter scenes
(``sim.evaluate``) and writes ``OUT/sweep.json``; the K with the best mean of single-object and clutter
attempt success (:func:`sim.choice.choose_opening`) is printed as the choice (``grasp calibrate
--opening-scale K``).

Usage: python scripts/opening_sweep.py MODEL.onnx OUT [--scales 1.0 1.15 1.3 1.45 1.6] [--seed 100]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from sim.choice import choose_opening
from sim.defaults import OPENING_SCALES
from sim.evaluate import validation_sweep
from sim.planners import ModelPlanner, OnnxModel
from sim.scene import Observation


class ScaledOpening(ModelPlanner):
    """The model's top grasp with its width (the commanded opening) times ``factor``."""

    def __init__(self, model: OnnxModel, factor: float) -> None:
        super().__init__(model, f"opening-x{factor:g}")
        self.factor = factor

    def plan(self, obs: Observation, rng: np.random.Generator) -> np.ndarray | None:
        rect = super().plan(obs, rng)
        if rect is not None:
            rect = rect.copy()
            rect[2] *= self.factor
        return rect


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("model", type=Path)
    ap.add_argument("out", type=Path)
    ap.add_argument("--scales", type=float, nargs="+", default=list(OPENING_SCALES))
    ap.add_argument("--single", type=int, default=120)
    ap.add_argument("--clutter", type=int, default=30)
    ap.add_argument("--seed", type=int, default=100)
    args = ap.parse_args()
    model = OnnxModel(args.model)
    planners = [ScaledOpening(model, k) for k in args.scales]
    by_name = validation_sweep(planners, args.out, args.seed, args.single, args.clutter)
    rows = {p.factor: by_name[p.name] for p in planners}
    best = choose_opening(rows).chosen
    (args.out / "sweep.json").write_text(json.dumps({"model": str(args.model), "config": vars(args) | {
        "model": str(args.model), "out": str(args.out)}, "rows": rows, "chosen": best}, indent=1))
    for k, r in rows.items():
        print(f"opening x{k:g}: single {r['single']:.3f}, clutter attempts {r['clutter_attempts']:.3f}")
    print(f"chosen: {best:g}")


if __name__ == "__main__":
    main()
