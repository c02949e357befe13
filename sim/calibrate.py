"""Trials for score calibration: execute each of a model's top-``ranks`` grasps on the same scene.

The top-1 grasp alone scores high almost always; executing ranks 1..R of every
scene (each on a fresh rebuild of the scene) spreads the scores over the range the
service returns.  Single-object scenes and the first attempt of each clutter scene
(the scenes of :func:`sim.evaluate.eval_scenes`) give (score, lifted) pairs;
``summarise`` reports the expected calibration error as is and after a Platt fit.

Writes ``trials.json`` (every trial and the summary) and ``reliability.png``.
"""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

import numpy as np
from tqdm import tqdm

from grasp.evaluation.calibration import expected_calibration_error, fit_platt, reliability, reliability_diagram
from sim.evaluate import EvaluateConfig, eval_scenes
from sim.planners import OnnxModel
from sim.scene import World
from sim.trial import execute, scene_layout

TRIALS = "trials.json"
DIAGRAM = "reliability.png"


def collect(cfg: EvaluateConfig, model: OnnxModel, ranks: int, progress: bool = True) -> list[dict]:
    """(score, lifted) of ranks 1..``ranks`` on every scene of ``cfg`` (clutter: the full scene only)."""
    if ranks < 1:
        raise ValueError(f"ranks must be >= 1, got {ranks}")
    cfg.validate()
    trials: list[dict] = []
    with World() as world:
        single, clutter = eval_scenes(world, cfg)
        scenes = [("single", i, s) for i, s in enumerate(single)] + [("clutter", i, s) for i, s in enumerate(clutter)]
        for setting, i, spec in tqdm(scenes, unit="scene", desc="calibration trials", disable=not progress):
            world.build(spec)
            obs = world.render(0)
            ranked = model.predict(obs.rgb, obs.calibration)
            layout = scene_layout(world, spec) if len(spec.objects) > 1 else None
            for r, (rect, score) in enumerate(zip(ranked.rects[:ranks], ranked.scores[:ranks], strict=True)):
                result = execute(world, spec, obs.plan(rect), None, layout)
                trials.append({"setting": setting, "scene": i, "rank": r + 1, "score": float(score),
                               "lifted": bool(result.success), "reason": result.reason})
    return trials


def summarise(trials: list[dict]) -> dict:
    """ECE of the scores as they are, of the top-1 trials, and a Platt fit (with its in-sample ECE)."""
    s = np.array([t["score"] for t in trials])
    y = np.array([t["lifted"] for t in trials])
    top = np.array([t["rank"] == 1 for t in trials])
    platt = fit_platt(s, y)
    return {
        "trials": len(trials),
        "lift_rate": float(y.mean()),
        "top1_lift_rate": float(y[top].mean()) if top.any() else None,
        "ece": expected_calibration_error(s, y),
        "ece_top1": expected_calibration_error(s[top], y[top]) if top.any() else None,
        "reliability": reliability(s, y),
        "platt_fit": asdict(platt),
        "ece_after_fit_in_sample": expected_calibration_error(platt(s), y),
    }


def run_calibration_trials(cfg: EvaluateConfig, model: OnnxModel, ranks: int, out: str | Path,
                           title: str, progress: bool = True) -> dict:
    """Collect the trials, write ``trials.json`` and ``reliability.png`` to ``out``; returns the summary."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    trials = collect(cfg, model, ranks, progress)
    if len(trials) < 2:
        raise ValueError(f"only {len(trials)} trial(s): the model found no grasps; nothing to calibrate")
    summary = summarise(trials)
    (out / TRIALS).write_text(json.dumps({"config": asdict(cfg), "ranks": ranks, "model": str(model.path),
                                          "summary": summary, "trials": trials}, indent=1))
    s = np.array([t["score"] for t in trials])
    y = np.array([t["lifted"] for t in trials])
    reliability_diagram(s, y, out / DIAGRAM, title)
    return summary
