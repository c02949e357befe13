"""The :class:`BaxterBackend` interface on the simulated cell (IK: PyBullet's, checked by FK)."""

from __future__ import annotations

import math

import numpy as np
import pybullet as pb

from robot.backends.base import (
    DEFAULT_SPEED_RATIO,
    JOINT_TOLERANCE_RAD,
    BaxterBackend,
    Pose,
    RobotError,
    RobotState,
    joint_names,
)
from sim.cell.world import FINGER_TRAVEL_M, SimWorld
from sim.physics import TIME_STEP

__all__ = ["SimBaxter"]

ARM_FORCE = 300.0
ARM_MAX_VELOCITY = 0.6  # rad/s at the SDK's default speed ratio; faster lifts shake light objects loose
FINGER_FORCE = 20.0
FINGER_FRICTION = 1.0
GEAR_ERP = 0.1
GEAR_FORCE = 100.0
FINGER_STOPPED = 1e-4  # m/s
IK_ITERATIONS = 200
IK_RESIDUAL = 1e-4
IK_ACCEPT_M = 0.01
IK_ACCEPT_RAD = 0.05
HOME_POSITION = (0.45, 0.75, 0.10)  # out of the fixed camera's view
VISION_HEIGHT = 0.35  # hand camera: endpoint this far above the table centre


class SimBaxter(BaxterBackend):
    """The :class:`BaxterBackend` interface on a :class:`SimWorld` (IK: PyBullet's, checked by FK)."""

    def __init__(self, world: SimWorld, limb: str = "left") -> None:
        self.world = world
        self.limb = limb
        self.p = world.p
        self.ee = world.link_index[f"{limb}_gripper"]
        self.arm = joint_names(limb)
        side = limb[0]
        self.fingers = (
            world.joint_index[f"{side}_gripper_l_finger_joint"],
            world.joint_index[f"{side}_gripper_r_finger_joint"],
        )
        for link in (
            f"{side}_gripper_l_finger",
            f"{side}_gripper_r_finger",
            f"{side}_gripper_l_finger_tip",
            f"{side}_gripper_r_finger_tip",
        ):
            self.p.changeDynamics(world.robot, world.link_index[link], lateralFriction=FINGER_FRICTION)
        # Baxter's fingers are coupled (URDF mimic, multiplier -1): a gear constraint does it here
        gear = self.p.createConstraint(
            world.robot, self.fingers[0], world.robot, self.fingers[1], pb.JOINT_GEAR, [0, 1, 0], [0, 0, 0], [0, 0, 0]
        )
        self.p.changeConstraint(gear, gearRatio=1, erp=GEAR_ERP, maxForce=GEAR_FORCE)
        self.p.setJointMotorControl2(world.robot, self.fingers[1], pb.VELOCITY_CONTROL, targetVelocity=0, force=0)
        self._enabled = False
        self._calibrated = False
        self._max_velocity = ARM_MAX_VELOCITY
        self.motions = 0  # commanded arm and gripper motions (go_home's teleport is not one)
        self._gripper_target = 100.0
        self._set_fingers(100.0)
        self.go_home()

    def _joint(self, name: str) -> float:
        return self.p.getJointState(self.world.robot, self.world.joint_index[name])[0]

    def _set_fingers(self, percent: float) -> None:
        q = float(np.clip(percent, 0, 100)) / 100 * FINGER_TRAVEL_M
        self.p.setJointMotorControl2(
            self.world.robot, self.fingers[0], pb.POSITION_CONTROL, targetPosition=q, force=FINGER_FORCE
        )

    def go_home(self) -> None:
        """Teleport the arm, gripper down, out of the fixed camera's view -- or, for a hand camera,
        to the vision pose ``VISION_HEIGHT`` above the table centre."""
        if self.world.calib.hand_eye:
            target = self.world.table_centre() + np.array([0.0, 0.0, VISION_HEIGHT])
        else:
            target = np.array(HOME_POSITION)
        sol = self.solve_ik(target, np.array([0.0, 1.0, 0.0, 0.0]))
        if sol is None:
            raise RobotError("simulated Baxter: home pose unreachable")
        for name, v in sol.items():
            self.p.resetJointState(self.world.robot, self.world.joint_index[name], v)
        self._hold(sol)

    def _hold(self, joints: dict[str, float]) -> None:
        for name, target in joints.items():
            self.p.setJointMotorControl2(
                self.world.robot,
                self.world.joint_index[name],
                pb.POSITION_CONTROL,
                targetPosition=target,
                force=ARM_FORCE,
                maxVelocity=self._max_velocity,
            )

    def enable(self, timeout_s: float = 5.0) -> None:
        self._enabled = True

    def state(self) -> RobotState:
        q = self._joint(f"{self.limb[0]}_gripper_l_finger_joint")
        return RobotState(
            self._enabled,
            self._calibrated,
            True,
            100 * q / FINGER_TRAVEL_M,
            gripping=self._calibrated and self._gripper_target < 100 * q / FINGER_TRAVEL_M - 1.0,
            joints={n: self._joint(n) for n in self.arm},
        )

    def endpoint_pose(self) -> Pose:
        return self.world.link_pose(f"{self.limb}_gripper")

    def solve_ik(self, position: np.ndarray, orientation: np.ndarray) -> dict[str, float] | None:
        saved = [self.p.getJointState(self.world.robot, i)[0] for i in self.movable_arm()]
        sol = self.p.calculateInverseKinematics(
            self.world.robot,
            self.ee,
            list(map(float, position)),
            list(map(float, orientation)),
            maxNumIterations=IK_ITERATIONS,
            residualThreshold=IK_RESIDUAL,
        )
        by_name = dict(
            zip(
                [self.p.getJointInfo(self.world.robot, i)[1].decode() for i in self.world.movable],
                sol,
                strict=True,
            )
        )
        joints = {n: float(by_name[n]) for n in self.arm}
        # verify with forward kinematics, then restore the arm
        for n, v in joints.items():
            self.p.resetJointState(self.world.robot, self.world.joint_index[n], v)
        p, q = self.endpoint_pose()
        for i, v in zip(self.movable_arm(), saved, strict=True):
            self.p.resetJointState(self.world.robot, i, v)
        ang = 2 * math.acos(min(1.0, abs(float(np.dot(q, orientation)) / np.linalg.norm(orientation))))
        if np.linalg.norm(p - position) > IK_ACCEPT_M or ang > IK_ACCEPT_RAD:
            return None
        return joints

    def movable_arm(self) -> list[int]:
        return [self.world.joint_index[n] for n in self.arm]

    def move_to_joints(
        self, joints: dict[str, float], timeout_s: float = 4.0, tolerance: float = JOINT_TOLERANCE_RAD
    ) -> bool:
        """Drive the joints with position motors, stepping physics (``timeout_s`` of simulated time)."""
        self.motions += 1
        self._hold(joints)
        target = np.array(list(joints.values()))
        for _ in range(int(timeout_s / TIME_STEP)):
            self.world.step()
            cur = np.array([self._joint(n) for n in joints])
            if np.all(np.abs(cur - target) <= tolerance):
                return True
        return False

    def set_speed_ratio(self, ratio: float) -> None:
        """Every joint's speed limit scaled from :data:`ARM_MAX_VELOCITY` at the SDK's default ratio."""
        if not 0 < ratio <= 1:
            raise RobotError(f"speed ratio {ratio} outside (0, 1]")
        self._max_velocity = ARM_MAX_VELOCITY * ratio / DEFAULT_SPEED_RATIO

    def gripper_calibrate(self, timeout_s: float = 10.0) -> None:
        self._calibrated = True
        self.gripper_go(100.0)

    def gripper_go(self, position: float, timeout_s: float = 1.0) -> None:
        if not self._calibrated:
            raise RobotError("gripper not calibrated: calibrate it first")
        self.motions += 1
        self._gripper_target = float(position)
        self._set_fingers(position)
        target = float(np.clip(position, 0, 100)) / 100 * FINGER_TRAVEL_M
        still = 0
        for _ in range(int(timeout_s / TIME_STEP)):
            self.world.step()
            q, v = self.p.getJointState(self.world.robot, self.fingers[0])[:2]
            if abs(q - target) < 1e-4:
                return
            still = still + 1 if abs(v) < FINGER_STOPPED else 0
            if still > 10:
                return  # stopped on an object
