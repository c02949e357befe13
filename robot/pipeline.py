"""The pick pipeline, one for the real cell and the simulated one.

service result -> **select** a grasp (:mod:`robot.selection`) -> **locate** it: gripper pose in ``base``
(:func:`robot.pose.grasp_to_pose`, the frame's depth or the table plane) -> **check** it (:mod:`robot.safety`)
-> **plan** every IK (:func:`robot.pick.plan_pick`) -> **execute** (:func:`robot.pick.execute_pick`).

:func:`attempt_pick` runs the steps and returns a :class:`PickAttempt` saying where it stopped; nothing
before ``execute`` moves the arm.  The CLI turns a stop into its exit code (:func:`PickAttempt.raise_if_stopped`),
the simulated runs into their per-trial records.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from robot.backends.base import BaxterBackend
from robot.calibration import Calibration, CalibrationError
from robot.detections import GraspCandidates
from robot.pick import PickError, PickPlan, PickReport, execute_pick, plan_pick
from robot.pose import GripperPose, PoseError, grasp_to_pose
from robot.safety import SafetyError, check_pose
from robot.selection import Selected, SelectionRule, select_grasp
from robot.sources import CapturedFrame

__all__ = ["Refused", "PickAttempt", "attempt_pick", "STOPS_BEFORE_MOTION", "STOPS_IN_MOTION"]

# Where an attempt stopped (the simulated runs' record outcomes)
NO_GRASP = "no_grasp"  # nothing qualified under the selection rule
POSE_ERROR = "pose_error"  # the grasp could not be turned into a gripper pose
REFUSED = "refused"  # a safety check failed
NO_IK = "no_ik"  # a pose of the sequence has no IK solution
MOTION_FAILED = "motion_failed"  # a step of the executed sequence failed
PLANNED = "planned"  # plan only: every IK solved, nothing moved
EXECUTED = "executed"  # the whole sequence ran
STOPS_BEFORE_MOTION = (NO_GRASP, POSE_ERROR, REFUSED)
STOPS_IN_MOTION = (NO_IK, MOTION_FAILED)  # no_ik: nothing moved either, but the pick failed, not refused


class Refused(RuntimeError):
    """No grasp qualified or a safety check failed: nothing was commanded."""


@dataclass(frozen=True)
class PickAttempt:
    """One pass through the pipeline: how far it got (``stage``), why it stopped (``reason``), and what
    each step produced so far (``selected``, ``pose``, ``plan``, ``report``; ``None`` where not reached)."""

    stage: str
    reason: str = ""
    selected: Selected | None = None
    pose: GripperPose | None = None
    plan: PickPlan | None = None
    report: PickReport | None = None

    @property
    def done(self) -> bool:
        """The pipeline ran to its end (executed, or planned with ``plan_only``)."""
        return self.stage in (PLANNED, EXECUTED)

    def raise_if_stopped(self) -> None:
        """:class:`Refused` for a stop before any motion was planned, :class:`PickError` for a failed pick."""
        if self.stage in STOPS_BEFORE_MOTION:
            raise Refused(self.reason)
        if self.stage in STOPS_IN_MOTION:
            raise PickError(self.reason)

    def to_json(self) -> dict:
        """The CLI's output line for a finished attempt."""
        assert self.pose is not None and self.plan is not None
        if self.report is None:
            return {"pose": self.pose.to_json(), "planned": list(self.plan.joints), "moved": False}
        return {"pose": self.pose.to_json(), "pick": self.report.to_json(), "moved": True}


def attempt_pick(
    robot: BaxterBackend,
    det: GraspCandidates,
    frame: CapturedFrame,
    calib: Calibration,
    rule: SelectionRule,
    use_depth: bool = True,
    plan_only: bool = False,
    on_step: Callable[[str], None] | None = None,
) -> PickAttempt:
    """Select, locate, check, plan and (unless ``plan_only``) execute one pick from ``det``, the service's
    answer to ``frame``; ``on_step(name)`` is called after each executed step (see :func:`execute_pick`)."""
    sel = select_grasp(det, rule)
    if sel is None:
        return PickAttempt(NO_GRASP, f"no grasp qualifies in frame {det.frame_id} ({len(det)} candidates)")
    stage, pose = POSE_ERROR, None
    try:
        pose = grasp_to_pose(
            sel.rect,
            calib,
            calib.base_from_camera(frame.endpoint_pose),
            depth=frame.depth if use_depth else None,
            score=sel.score,
            stamp_ns=frame.stamp_ns,
        )
        stage = REFUSED
        check_pose(pose, calib, age_s=det.age_s())
    except (SafetyError, PoseError, CalibrationError) as e:
        return PickAttempt(stage, str(e), sel, pose)
    try:
        plan = plan_pick(robot, pose, calib)
    except PickError as e:
        return PickAttempt(NO_IK, str(e), sel, pose)
    if plan_only:
        return PickAttempt(PLANNED, "", sel, pose, plan)
    robot.enable()
    try:
        report = execute_pick(robot, plan, on_step=on_step)
    except PickError as e:
        return PickAttempt(MOTION_FAILED, str(e), sel, pose, plan)
    return PickAttempt(EXECUTED, "", sel, pose, plan, report)
