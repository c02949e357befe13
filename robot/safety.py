"""Last checks before any motion: workspace box, gripper range, result age."""

from __future__ import annotations

from robot.calibration import Calibration
from robot.pose import GripperPose

__all__ = ["SafetyError", "check_pose", "check_age"]

# A finger may come down on a surface this far above its tip (m): the depth noise of a surface it clears.
LANDING_TOLERANCE = 0.005


class SafetyError(RuntimeError):
    """A command was refused; the message says why.  Nothing was sent to the robot."""


def check_age(age_s: float, max_age_s: float) -> None:
    """Refuse results older than ``max_age_s`` seconds (or from the future: a clock problem)."""
    if age_s > max_age_s:
        raise SafetyError(f"stale grasp: {age_s:.3f} s old > limit {max_age_s:.3f} s")
    if age_s < -max_age_s:
        raise SafetyError(f"grasp stamped {-age_s:.3f} s in the future: check the clocks")


def check_pose(pose: GripperPose, calib: Calibration, age_s: float | None = None) -> None:
    """Raise :class:`SafetyError` unless the grasp, hover and lift poses are safe to command."""
    if age_s is not None:
        check_age(age_s, calib.pick.max_age_s)
    if pose.frame_id != "base":
        raise SafetyError(f"pose is in frame {pose.frame_id!r}, expected 'base'")
    g = calib.gripper
    if not g.min_opening <= pose.opening <= g.max_opening:
        raise SafetyError(
            f"grasp opening {pose.opening * 1000:.1f} mm outside the gripper range "
            f"[{g.min_opening * 1000:.1f}, {g.max_opening * 1000:.1f}] mm"
        )
    if pose.held_width is not None and pose.held_width < g.min_opening:
        raise SafetyError(
            f"between the jaws, {pose.held_width * 1000:.1f} mm stands at the fingertips' height: the gripper "
            f"closes to {g.min_opening * 1000:.1f} mm and would not hold it"
        )
    if pose.landing_z is not None and pose.landing_z > pose.position[2] + LANDING_TOLERANCE:
        raise SafetyError(
            f"a finger would come down on a surface {(pose.landing_z - pose.position[2]) * 1000:.1f} mm above "
            "the fingertips' grasp height and stop the descent"
        )
    ws = calib.workspace
    for name, p in (
        ("grasp", pose.position),
        ("hover", pose.shifted(calib.pick.hover_height).position),
        ("lift", pose.shifted(calib.pick.lift_height).position),
    ):
        if not ws.contains(p):
            raise SafetyError(
                f"{name} position {[round(float(v), 3) for v in p]} outside the workspace "
                f"box {list(ws.min)}..{list(ws.max)}"
            )
