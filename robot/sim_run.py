"""``robot pick --sim``: render -> service -> select -> pose -> IK -> grasp -> lift, over many trials."""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from robot.calibration import Calibration
from robot.detections import Detections
from robot.pick import PickError, PickReport, execute_pick, plan_pick
from robot.pose import PoseError, grasp_to_pose
from robot.safety import SafetyError, check_pose
from robot.selection import Selected, SelectionRule, select_grasp
from robot.simulation import HELD_OUT, SimBaxter, SimWorld
from robot.sources import CallableSource, CapturedFrame
from robot.streaming import ServiceUnavailable

__all__ = ["SimRunConfig", "run_sim_picks"]

LOG = logging.getLogger(__name__)
LIFT_SUCCESS_FRACTION = 0.5  # object raised by at least half the lift height
CUBE_URDF = "cube_small.urdf"
MS_PER_S = 1000.0


@dataclass(frozen=True)
class SimRunConfig:
    trials: int = 20
    seed: int = 0
    objects: str = "held-out"  # or "cubes"
    use_depth: bool = True


class PickFailed(Exception):
    """A simulated pick stopped before the lift; ``stage`` is the record's outcome for it:
    ``pose_error``, ``refused`` (safety check), ``no_ik`` or ``motion_failed``."""

    def __init__(self, stage: str, reason: str) -> None:
        super().__init__(reason)
        self.stage = stage


def attempt_pick(robot: SimBaxter, world: SimWorld, calib: Calibration, frame: CapturedFrame, det: Detections,
                 sel: Selected, use_depth: bool, rec: dict, on_step: Callable[[str], None] | None = None
                 ) -> PickReport:
    """The selected grasp -> pose -> safety check -> IK plan -> execution (``rec["opening_m"]`` set on the way).

    Raises :class:`PickFailed` naming the step that stopped it.
    """
    stage = "pose_error"
    try:
        pose = grasp_to_pose(sel.rect, calib, world.camera_pose(), depth=frame.depth if use_depth else None,
                             score=sel.score, stamp_ns=frame.stamp_ns)
        rec["opening_m"] = round(pose.opening, 4)
        stage = "refused"
        check_pose(pose, calib, age_s=det.age_s())
        stage = "no_ik"
        plan = plan_pick(robot, pose, calib)
        stage = "motion_failed"
        return execute_pick(robot, plan, on_step=on_step)
    except (SafetyError, PickError, PoseError) as e:
        raise PickFailed(stage, str(e)) from e


def run_sim_picks(calib: Calibration, detect, cfg: SimRunConfig, rule: SelectionRule | None = None) -> dict:
    """Run ``cfg.trials`` single-object picks; ``detect(CapturedFrame) -> Detections`` is the service.

    Returns a JSON-able summary with the success rate and per-trial records.
    """
    rule = rule or SelectionRule()
    world = SimWorld(calib, seed=cfg.seed)
    try:
        robot = SimBaxter(world, calib.pick.limb)
        robot.enable()
        source = CallableSource(world.render, name="sim-camera")
        rng = np.random.default_rng(cfg.seed)
        indices = rng.permutation(np.array(HELD_OUT))
        records, service_ms, model = [], [], ("", "")
        for i in range(cfg.trials):
            t0 = time.monotonic()
            world.clear_objects()
            robot.go_home()
            index = int(indices[i % len(indices)])
            obj = world.spawn_object(index, path=CUBE_URDF if cfg.objects == "cubes" else None)
            frame = source.read()
            rec = {
                "trial": i,
                "object": CUBE_URDF if cfg.objects == "cubes" else f"random_urdfs/{index:03d}",
                "success": False,
            }
            ts = time.monotonic()
            try:
                det: Detections = detect(frame)
            except ServiceUnavailable as e:  # one failed request does not end the run
                rec.update(outcome="service_error", reason=str(e), seconds=round(time.monotonic() - t0, 2))
                records.append(rec)
                continue
            service_ms.append((time.monotonic() - ts) * MS_PER_S)
            model = (det.model, det.model_version)
            rec["candidates"] = len(det)
            sel = select_grasp(det, rule)
            if sel is None:
                rec["outcome"] = "no_grasp"
            else:
                rec["score"] = round(sel.score, 4)
                try:
                    report = attempt_pick(robot, world, calib, frame, det, sel, cfg.use_depth, rec)
                    gain = world.object_height_gain(obj)
                    rec["lifted_m"] = round(gain, 4)
                    rec["success"] = bool(gain > LIFT_SUCCESS_FRACTION * calib.pick.lift_height)
                    rec["outcome"] = "lifted" if rec["success"] else ("dropped" if report.holding else "missed")
                except PickFailed as e:
                    rec["outcome"], rec["reason"] = e.stage, str(e)
            rec["seconds"] = round(time.monotonic() - t0, 2)
            LOG.info("trial %d: %s", i, rec)
            records.append(rec)
        outcomes: dict[str, int] = {}
        for r in records:
            outcomes[r["outcome"]] = outcomes.get(r["outcome"], 0) + 1
        successes = sum(r["success"] for r in records)
        return {
            "trials": len(records),
            "successes": successes,
            "success_rate": round(successes / max(1, len(records)), 4),
            "outcomes": outcomes,
            "objects": "cube_small"
            if cfg.objects == "cubes"
            else f"random_urdfs {HELD_OUT.start}-{HELD_OUT.stop - 1} (held out)",
            "model": model[0],
            "model_version": model[1],
            "depth": cfg.use_depth,
            "seed": cfg.seed,
            "service_ms_mean": round(float(np.mean(service_ms)), 1) if service_ms else None,
            "trial_s_mean": round(float(np.mean([r["seconds"] for r in records])), 2) if records else None,
            "records": records,
        }
    finally:
        world.close()
