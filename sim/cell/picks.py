"""``robot pick --sim``: render -> service -> the pick pipeline (select, pose, safety, IK, grasp, lift), many trials."""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial

import numpy as np

from robot.calibration import Calibration
from robot.detections import GraspCandidates
from robot.pipeline import EXECUTED, NO_GRASP, PickAttempt
from robot.selection import SelectionRule
from robot.sources import CallableSource, CapturedFrame
from robot.streaming import ServiceUnavailable
from sim.cell.baxter import SimBaxter
from sim.cell.trials import (
    LIFT_SUCCESS_FRACTION,
    RunConfig,
    TimedService,
    count_outcomes,
    grasp_record,
    picks_until_held,
    retry_looks,
    run_summary,
)
from sim.cell.world import SimObject, SimWorld
from sim.objects import EVAL_IDS, ID_POOLS

__all__ = ["SimRunConfig", "run_sim_picks"]

LOG = logging.getLogger(__name__)
CUBE_URDF = "cube_small.urdf"
CUBES = "cubes"  # the --objects pool of one small cube
OBJECT_POOLS = (*ID_POOLS, CUBES)  # what robot pick --sim --objects accepts
LIFTED = "lifted"


@dataclass(frozen=True, kw_only=True)
class SimRunConfig(RunConfig):
    objects: str = "held-out"  # a key of sim.objects.ID_POOLS (held out: reported figures), or CUBES

    def __post_init__(self) -> None:
        if self.objects not in OBJECT_POOLS:
            raise ValueError(f"objects must be one of {', '.join(OBJECT_POOLS)}, got {self.objects!r}")


def run_sim_picks(
    calib: Calibration,
    detect: Callable[[CapturedFrame], GraspCandidates],
    cfg: SimRunConfig,
    rule: SelectionRule | None = None,
) -> dict:
    """Run ``cfg.trials`` single-object picks; ``detect(CapturedFrame) -> GraspCandidates`` is the service.

    Returns a JSON-able summary with the success rate and per-trial records.
    """
    rule = rule or SelectionRule()
    service = TimedService(detect)
    world = SimWorld(calib, seed=cfg.seed)
    try:
        robot = SimBaxter(world, calib.pick.limb)
        robot.enable()
        source = CallableSource(world.render, name="sim-camera")
        rng = np.random.default_rng(cfg.seed)
        pool = ID_POOLS.get(cfg.objects, EVAL_IDS)
        indices = rng.permutation(np.array(pool))
        records = []
        for i in range(cfg.trials):
            t0 = time.monotonic()
            world.clear_objects()
            robot.go_home()
            index = int(indices[i % len(indices)])
            obj = world.spawn_object(index, path=CUBE_URDF if cfg.objects == CUBES else None)
            frame = source.read()
            rec = {
                "trial": i,
                "object": CUBE_URDF if cfg.objects == CUBES else f"random_urdfs/{index:03d}",
                "success": False,
            }
            try:
                det = service(frame)
            except ServiceUnavailable as e:  # one failed request does not end the run
                rec.update(outcome="service_error", reason=str(e), seconds=round(time.monotonic() - t0, 2))
                records.append(rec)
                continue
            rec["candidates"] = len(det)
            look = retry_looks(det, frame, source, service)
            outcome = partial(_attempt_outcome, world=world, obj=obj, lift_height=calib.pick.lift_height)
            rec.update(picks_until_held(robot, look, calib, rule, cfg.use_depth, outcome))
            rec["seconds"] = round(time.monotonic() - t0, 2)
            LOG.info("trial %d: %s", i, rec)
            records.append(rec)
        successes = sum(r["success"] for r in records)
        first = sum(r.get("first_outcome") == LIFTED for r in records)
        return {
            "trials": len(records),
            "successes": successes,
            "success_rate": round(successes / max(1, len(records)), 4),
            "first_attempt_successes": first,
            "first_attempt_success_rate": round(first / max(1, len(records)), 4),
            "outcomes": count_outcomes(records),
            "objects": "cube_small"
            if cfg.objects == CUBES
            else f"random_urdfs {pool.start}-{pool.stop - 1} ({cfg.objects})",
            **run_summary(records, service, cfg, calib),
        }
    finally:
        world.close()


def _attempt_outcome(attempt: PickAttempt, world: SimWorld, obj: SimObject, lift_height: float) -> dict:
    """One attempt's record: its grasp, and where it stopped or what the object did (lifted, dropped, missed)."""
    out: dict = {"success": False, **grasp_record(attempt)}
    if attempt.stage == EXECUTED:
        gain = world.object_height_gain(obj)
        out["lifted_m"] = round(gain, 4)
        out["success"] = bool(gain > LIFT_SUCCESS_FRACTION * lift_height)
        holding = attempt.report is not None and attempt.report.holding
        out["outcome"] = LIFTED if out["success"] else ("dropped" if holding else "missed")
    elif attempt.stage == NO_GRASP:
        out["outcome"] = NO_GRASP
    else:
        out["outcome"], out["reason"] = attempt.stage, attempt.reason
    return out
