"""Dry run: every command is logged (and kept in ``commands``), nothing is sent.

With ``inner`` given, read-only queries (state, endpoint pose, IK) go to that backend,
so a dry run against a real robot plans with its real IK without moving it.
"""

from __future__ import annotations

import json
import logging

import numpy as np

from robot.backends.base import BaxterBackend, Pose, RobotState, joint_names

__all__ = ["DryRunBackend"]

LOG = logging.getLogger(__name__)
NEUTRAL_POSITION = (0.58, 0.18, 0.10)
DOWN = (0.0, 1.0, 0.0, 0.0)


class DryRunBackend(BaxterBackend):
    """Logs ``{"op": ..., ...}`` JSON lines at INFO (message fields as sent); motions succeed instantly."""

    senses_grip = False

    def __init__(self, limb: str = "left", inner: BaxterBackend | None = None) -> None:
        self.limb = limb
        self.inner = inner
        self.commands: list[dict] = []
        self._enabled = False
        self._calibrated = False
        self._gripper = 0.0
        self._joints = {n: 0.0 for n in joint_names(limb)}

    def _log(self, op: str, **args) -> None:
        entry = {"op": op, **args}
        self.commands.append(entry)
        LOG.info("dry-run %s", json.dumps(entry, default=float))

    def enable(self, timeout_s: float = 5.0) -> None:
        self._log("enable", topic="/robot/set_super_enable", data=True)
        self._enabled = True

    def state(self) -> RobotState:
        if self.inner is not None:
            return self.inner.state()
        return RobotState(
            self._enabled, self._calibrated, self._calibrated, self._gripper, False, joints=dict(self._joints)
        )

    def endpoint_pose(self) -> Pose:
        if self.inner is not None:
            return self.inner.endpoint_pose()
        return np.array(NEUTRAL_POSITION), np.array(DOWN)

    def solve_ik(self, position: np.ndarray, orientation: np.ndarray) -> dict[str, float] | None:
        pos = [round(float(v), 4) for v in position]
        quat = [round(float(v), 5) for v in orientation]
        if self.inner is not None:
            sol = self.inner.solve_ik(position, orientation)
        else:
            sol = dict.fromkeys(joint_names(self.limb), 0.0)
        self._log(
            "solve_ik",
            service=f"/ExternalTools/{self.limb}/PositionKinematicsNode/IKService",
            position=pos,
            orientation=quat,
            frame_id="base",
            solved=sol is not None,
        )
        return sol

    def move_to_joints(self, joints: dict[str, float], timeout_s: float = 15.0, tolerance: float = 0.008726646) -> bool:
        self._log(
            "joint_command",
            topic=f"/robot/limb/{self.limb}/joint_command",
            mode=1,
            names=list(joints),
            command=[round(float(v), 5) for v in joints.values()],
        )
        self._joints.update(joints)
        return True

    def set_speed_ratio(self, ratio: float) -> None:
        self._log("speed_ratio", topic=f"/robot/limb/{self.limb}/set_speed_ratio", data=round(float(ratio), 3))

    def gripper_calibrate(self, timeout_s: float = 10.0) -> None:
        self._log("gripper", topic=f"/robot/end_effector/{self.limb}_gripper/command", cmd="calibrate")
        self._calibrated = True
        self._gripper = 100.0

    def gripper_go(self, position: float, timeout_s: float = 5.0) -> None:
        self._log(
            "gripper",
            topic=f"/robot/end_effector/{self.limb}_gripper/command",
            cmd="go",
            args={"position": round(float(position), 2)},
        )
        self._gripper = float(position)
