"""Validation experiment (not shipped): rank v7's grasps by how much its eight views agree.

Each candidate's score logit is the mean over the eight symmetric views minus ``beta`` times their standard
deviation (then calibrated as the checkpoint says), so a grasp the views disagree on ranks lower. Runs the
averaged net in torch (``grasp.models.multigrasp.SymmetryAveraged``), executes the top grasp for each beta on the
same validation scenes (objects 800-899) and prints single-object and clutter attempt success; beta 0 is v7.

Usage: python scripts/spread_sweep.py OUT [--checkpoint models/checkpoints/multigrasp-v8.pt] [--seed 100]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from grasp.framing import DEFAULT_SCALE, frame_to_input
from grasp.models import load_checkpoint
from grasp.models.multigrasp import SymmetryAveraged
from grasp.models.symmetry import transform
from grasp.postprocess import rank_grasps
from sim.camera import frame_scale
from sim.evaluate import validation_sweep
from sim.scene import Observation


class ViewSpread:
    """The averaged net's rects, and its per-view score logits (V, NA, H, W), for one network input at a time."""

    def __init__(self, checkpoint: Path) -> None:
        model, _ = load_checkpoint(checkpoint)
        self.avg = SymmetryAveraged(model.eval())
        self._last: tuple[bytes, tuple[np.ndarray, np.ndarray]] | None = None

    def __call__(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        key = x.tobytes()
        if self._last is None or self._last[0] != key:  # the planners of one scene see the same frame
            avg, n = self.avg, len(self.avg.symmetries)
            with torch.no_grad():
                xt = torch.from_numpy(x)
                logits, offsets = avg.model(torch.cat([transform(xt, w) for w in avg.symmetries]))
                views = [avg._undo(lg, off, w) for lg, off, w in
                         zip(logits.chunk(n), offsets.chunk(n), avg.symmetries, strict=True)]
                per_view = torch.stack([lg for lg, _ in views])
                rects, _ = avg.model.contract(per_view.mean(0), torch.stack([off for _, off in views]).mean(0))
            self._last = key, (rects[0].numpy(), per_view[:, 0].numpy())
        return self._last[1]


class Spread:
    """The top grasp by mean - beta * std of the views' logits."""

    def __init__(self, views: ViewSpread, beta: float) -> None:
        self.views, self.beta, self.name = views, beta, f"spread-{beta:g}"

    def plan(self, obs: Observation, rng: np.random.Generator) -> np.ndarray | None:
        cfg = self.views.avg.config
        net, framing = frame_to_input(obs.rgb, cfg.input_size, scale=frame_scale(DEFAULT_SCALE))
        rects, logits = self.views(np.ascontiguousarray(net.transpose(2, 0, 1)[None].astype(np.float32)))
        z = (logits.mean(0) - self.beta * logits.std(0)) * cfg.score_scale + cfg.score_shift
        ranked = rank_grasps(rects, 1 / (1 + np.exp(-z.reshape(-1))), top_k=1)
        return framing.to_frame(ranked.rects)[0] if len(ranked.rects) else None


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("--checkpoint", type=Path, default=Path(__file__).resolve().parents[1]
                    / "models" / "checkpoints" / "multigrasp-v8.pt")
    ap.add_argument("--seed", type=int, default=100)
    ap.add_argument("--betas", type=float, nargs="+", default=[0.0, 0.5, 1.0, 2.0])
    args = ap.parse_args()
    torch.set_num_threads(1)
    views = ViewSpread(args.checkpoint)
    planners = [Spread(views, b) for b in args.betas]
    rows = validation_sweep(planners, args.out, args.seed)
    (args.out / "sweep.json").write_text(json.dumps({"checkpoint": str(args.checkpoint), "seed": args.seed,
                                                     "rows": rows}, indent=1))
    print(json.dumps(rows))


if __name__ == "__main__":
    main()
