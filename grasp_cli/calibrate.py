"""``grasp calibrate``: fit the multi-grasp score to executed trials (Platt scaling) into a new checkpoint.

The trials come from ``grasp sim calibrate --model M.onnx`` run on validation
objects, with M exported from the same checkpoint.  The fitted map is composed
with any calibration the checkpoint holds already and saved in its config, so
``grasp export`` bakes it into the ONNX graph.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("calibrate", help="calibrate the multi-grasp score on executed trials",
                       description=__doc__)
    p.add_argument("--checkpoint", required=True, type=Path, help="multi-grasp checkpoint the trials' model came from")
    p.add_argument("--trials", required=True, type=Path, help="trials.json written by `grasp sim calibrate`")
    p.add_argument("--out", required=True, type=Path, help="calibrated checkpoint to write")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from grasp.evaluation.calibration import expected_calibration_error, fit_platt
    from grasp.models import load_checkpoint, save_checkpoint

    model, ckpt = load_checkpoint(args.checkpoint)
    if ckpt["arch"] != "multigrasp":
        raise ValueError(f"{args.checkpoint} is a {ckpt['arch']} checkpoint; only multi-grasp scores are calibrated")
    record = json.loads(args.trials.read_text())
    trials = record.get("trials") if isinstance(record, dict) else None
    if not trials:
        raise ValueError(f"{args.trials} holds no trials (expected the trials.json of `grasp sim calibrate`)")
    scores = np.array([t["score"] for t in trials])
    lifted = np.array([t["lifted"] for t in trials])
    platt = fit_platt(scores, lifted)
    if platt.scale <= 0:
        raise ValueError(f"the fitted scale {platt.scale:.3f} is not positive: higher scores do not lift more "
                         "often in these trials, so calibrating would reverse the ranking")
    cfg = model.config
    total = platt.compose(cfg.score_scale, cfg.score_shift)
    cfg.score_scale, cfg.score_shift = total.scale, total.shift
    extra = {k: v for k, v in ckpt.items() if k not in ("arch", "config", "state_dict", "normalization")}
    extra["calibration"] = {
        "trials": str(args.trials), "n": len(trials), "scenes": record.get("config"),
        "fit": {"scale": platt.scale, "shift": platt.shift},
        "ece_before": expected_calibration_error(scores, lifted),
        "ece_after_in_sample": expected_calibration_error(platt(scores), lifted),
    }
    save_checkpoint(args.out, model, **extra)
    print(json.dumps({"out": str(args.out), "score_scale": total.scale, "score_shift": total.shift,
                      **{k: extra["calibration"][k] for k in ("n", "ece_before", "ece_after_in_sample")}}))
    return 0
