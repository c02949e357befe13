"""``grasp calibrate``: fit a multi-grasp checkpoint's outputs to executed trials, into a new checkpoint.

* ``--opening-scale K``: the exported widths (the commanded openings) times ``K``, a value chosen on
  validation trials (``scripts/opening_sweep.py``) when the training labels measure the contact
  distance rather than an object-spanning opening.
* ``--trials trials.json`` (from ``grasp sim calibrate --model M.onnx`` on validation objects, M exported
  from the same checkpoint): Platt scaling of the score, composed with any calibration the
  checkpoint holds already.
* ``--reset``: first drop both (opening scale 1, the raw sigmoid score): the checkpoint to fine-tune from
  when a calibrated one is all there is (``grasp train --init``; validation then measures the raw outputs).

All go into the checkpoint's config, so ``grasp export`` bakes them into the ONNX graph.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("calibrate", help="calibrate the multi-grasp score (and opening) on executed trials",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoint", required=True, type=Path, help="multi-grasp checkpoint the trials' model came from")
    p.add_argument("--trials", type=Path, nargs="+", default=None,
                   help="trials.json written by `grasp sim calibrate` (several: pooled, e.g. one per setup family)")
    p.add_argument("--opening-scale", type=float, default=None, help="multiply the exported widths by this")
    p.add_argument("--reset", action="store_true", help="first drop any opening scale and score calibration")
    p.add_argument("--out", required=True, type=Path, help="calibrated checkpoint to write")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from grasp import manifest
    from grasp.models import load_checkpoint, save_checkpoint

    manifest.refuse_store_write(args.out)  # checkpoints enter models/ with their model, through ship
    if args.trials is None and args.opening_scale is None and not args.reset:
        raise ValueError("give --trials (score calibration), --opening-scale, --reset, or several")
    model, ckpt = load_checkpoint(args.checkpoint)
    if ckpt["arch"] != "multigrasp":
        raise ValueError(f"{args.checkpoint} is a {ckpt['arch']} checkpoint; only multi-grasp outputs are calibrated")
    extra = {k: v for k, v in ckpt.items() if k not in ("arch", "config", "state_dict", "normalization")}
    calibration = dict(extra.get("calibration") or {})
    if args.reset:
        model.config.opening_scale, model.config.score_scale, model.config.score_shift = 1.0, 1.0, 0.0
        calibration = {"reset_from": str(args.checkpoint)}
    if args.opening_scale is not None:
        if not 0.5 <= args.opening_scale <= 3.0:
            raise ValueError(f"--opening-scale {args.opening_scale} is outside 0.5-3")
        model.config.opening_scale = args.opening_scale
        calibration["opening_scale"] = args.opening_scale
    if args.trials is not None:
        calibration["score"] = _fit_score(model.config, args.trials)
    extra["calibration"] = calibration
    save_checkpoint(args.out, model, **extra)
    print(json.dumps({"out": str(args.out), "score_scale": model.config.score_scale,
                      "score_shift": model.config.score_shift, "opening_scale": model.config.opening_scale,
                      **{k: v for k, v in calibration.get("score", {}).items() if k != "scenes"}}))
    return 0


def _fit_score(cfg, trials_paths: list[Path]) -> dict:
    """Fit Platt scaling to the trials (pooled over the files) and compose it into ``cfg`` (in place); returns its
    record."""
    import numpy as np

    from grasp.evaluation.calibration import expected_calibration_error, fit_platt

    trials, configs = [], []
    for path in trials_paths:
        record = json.loads(path.read_text())
        found = record.get("trials") if isinstance(record, dict) else None
        if not found:
            raise ValueError(f"{path} holds no trials (expected the trials.json of `grasp sim calibrate`)")
        trials += found
        configs.append(record.get("config"))
    scores = np.array([t["score"] for t in trials])
    lifted = np.array([t["lifted"] for t in trials])
    platt = fit_platt(scores, lifted)
    if platt.scale <= 0:
        raise ValueError(f"the fitted scale {platt.scale:.3f} is not positive: higher scores do not lift more "
                         "often in these trials, so calibrating would reverse the ranking")
    total = platt.compose(cfg.score_scale, cfg.score_shift)
    cfg.score_scale, cfg.score_shift = total.scale, total.shift
    return {"trials": [str(p) for p in trials_paths], "n": len(trials), "scenes": configs,
            "fit": {"scale": platt.scale, "shift": platt.shift},
            "ece_before": expected_calibration_error(scores, lifted),
            "ece_after_in_sample": expected_calibration_error(platt(scores), lifted)}
