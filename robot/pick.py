"""The pick sequence, the same on every backend: plan every IK first, then move.

hover (``pick.hover_height`` above) -> open wider than the grasp -> descend -> close ->
lift -> hand-over pose (if configured) -> open; from the close to the release the joints move at
``pick.carry_speed_ratio`` when one is set.  If any pose has no IK solution the pick
is refused before the first motion.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from robot.backends.base import DEFAULT_SPEED_RATIO, BaxterBackend, RobotError
from robot.calibration import Calibration
from robot.pose import GripperPose

__all__ = ["PickError", "PickPlan", "PickReport", "plan_pick", "execute_pick"]

LOG = logging.getLogger(__name__)
HOLD_MIN_PERCENT = 2.0  # fingers stopped above this when closing on an object


class PickError(RobotError):
    """The pick cannot be planned (no IK) or failed during execution."""


@dataclass(frozen=True)
class PickPlan:
    grasp: GripperPose
    joints: dict[str, dict[str, float]]
    open_percent: float
    carry_speed_ratio: float | None = None  # the joints' speed ratio while something may be held


@dataclass
class PickReport:
    steps: list[dict] = field(default_factory=list)
    holding: bool = False  # the fingers stopped on something when they closed
    held_after_lift: bool = False  # ... and still did at the lift pose
    ok: bool = False

    def to_json(self) -> dict:
        return {"ok": self.ok, "holding": self.holding, "held_after_lift": self.held_after_lift, "steps": self.steps}


def plan_pick(backend: BaxterBackend, pose: GripperPose, calib: Calibration) -> PickPlan:
    """IK for hover, grasp, lift (and hand-over); :class:`PickError` if any is unreachable."""
    targets = {
        "hover": pose.shifted(calib.pick.hover_height),
        "grasp": pose,
        "lift": pose.shifted(calib.pick.lift_height),
    }
    joints: dict[str, dict[str, float]] = {}
    for name, target in targets.items():
        sol = backend.solve_ik(target.position, target.orientation)
        if sol is None:
            raise PickError(f"no IK solution for the {name} pose {[round(float(v), 3) for v in target.position]}")
        joints[name] = sol
    if calib.pick.handover is not None:
        h = calib.pick.handover
        sol = backend.solve_ik(h.translation, h.quat())
        if sol is None:
            raise PickError("no IK solution for the hand-over pose")
        joints["handover"] = sol
    return PickPlan(
        pose, joints, calib.gripper.percent(calib.gripper.open_width(pose.opening)), calib.pick.carry_speed_ratio
    )


def _holding(backend: BaxterBackend) -> bool:
    """The gripper says it holds something: gripping, or its fingers stopped short of closed."""
    st = backend.state()
    return st.gripping or st.gripper_position > HOLD_MIN_PERCENT


def execute_pick(
    backend: BaxterBackend,
    plan: PickPlan,
    move_timeout_s: float = 15.0,
    on_step: Callable[[str], None] | None = None,
) -> PickReport:
    """Run the planned sequence; stops at the first failed step (:class:`PickError`).

    ``on_step(name)`` is called after each step that succeeded (e.g. to see what is held at ``handover``).
    """
    report = PickReport()

    def step(name: str, fn, *args) -> None:
        t = time.monotonic()
        ok = fn(*args)
        ok = True if ok is None else bool(ok)
        report.steps.append({"step": name, "ok": ok, "seconds": round(time.monotonic() - t, 3)})
        LOG.info("pick step %s: %s", name, "ok" if ok else "FAILED")
        if not ok:
            raise PickError(f"pick step {name!r} failed")
        if on_step is not None:
            on_step(name)

    if not backend.state().gripper_calibrated:
        step("gripper_calibrate", backend.gripper_calibrate)
    step("hover", backend.move_to_joints, plan.joints["hover"], move_timeout_s)
    step("open", backend.gripper_go, plan.open_percent)
    step("descend", backend.move_to_joints, plan.joints["grasp"], move_timeout_s)
    step("close", backend.gripper_close)
    report.holding = _holding(backend)
    carry_timeout_s = move_timeout_s
    if plan.carry_speed_ratio is not None:
        backend.set_speed_ratio(plan.carry_speed_ratio)
        carry_timeout_s *= max(1.0, DEFAULT_SPEED_RATIO / plan.carry_speed_ratio)  # slower: as long as it takes
    try:
        step("lift", backend.move_to_joints, plan.joints["lift"], carry_timeout_s)
        report.held_after_lift = _holding(backend)
        if "handover" in plan.joints:
            step("handover", backend.move_to_joints, plan.joints["handover"], carry_timeout_s)
            step("release", backend.gripper_open)
    finally:
        if plan.carry_speed_ratio is not None:
            backend.set_speed_ratio(DEFAULT_SPEED_RATIO)
    report.ok = True
    return report
