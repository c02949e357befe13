"""The one robot interface: enable, endpoint pose, IK, joint moves, gripper, state."""

from __future__ import annotations

import abc
from dataclasses import dataclass

import numpy as np

__all__ = [
    "DEFAULT_SPEED_RATIO",
    "Pose",
    "RobotError",
    "RobotUnavailable",
    "RobotState",
    "BaxterBackend",
    "JOINTS",
    "joint_names",
]

Pose = tuple[np.ndarray, np.ndarray]  # position (3,), quaternion (x, y, z, w) (4,)
JOINTS = ("s0", "s1", "e0", "e1", "w0", "w1", "w2")
JOINT_TOLERANCE_RAD = 0.008726646  # the SDK's 0.5 degree
MOVE_TIMEOUT_S = 15.0
DEFAULT_SPEED_RATIO = 0.3  # the SDK's joint position speed ratio (of each joint's maximum speed) until changed
GRIPPER_OPEN = 100.0
GRIPPER_CLOSED = 0.0


def joint_names(limb: str) -> list[str]:
    """Baxter's joint names of one limb: ``left_s0`` ... ``left_w2``."""
    return [f"{limb}_{j}" for j in JOINTS]


class RobotError(RuntimeError):
    """A robot command failed (IK without solution, motion timeout, gripper error)."""


class RobotUnavailable(RobotError):
    """The robot (or its bridge / master) cannot be reached."""


@dataclass(frozen=True)
class RobotState:
    enabled: bool
    gripper_calibrated: bool
    gripper_ready: bool
    gripper_position: float
    gripping: bool
    error: bool = False
    joints: dict | None = None

    def to_json(self) -> dict:
        return {
            "enabled": self.enabled,
            "gripper_calibrated": self.gripper_calibrated,
            "gripper_ready": self.gripper_ready,
            "gripper_position": round(self.gripper_position, 2),
            "gripping": self.gripping,
            "error": self.error,
        }


class BaxterBackend(abc.ABC):
    """One limb of a Baxter and its electric gripper."""

    limb: str = "left"
    # its state shows what the fingers closed on (False: a dry run's gripper moves nowhere, so no pick is retried)
    senses_grip: bool = True

    @abc.abstractmethod
    def enable(self, timeout_s: float = 5.0) -> None:
        """Enable the motors; raise :class:`RobotError` if the robot does not report enabled."""

    @abc.abstractmethod
    def state(self) -> RobotState:
        """Current robot and gripper state."""

    @abc.abstractmethod
    def endpoint_pose(self) -> Pose:
        """``base <- endpoint`` of the limb."""

    @abc.abstractmethod
    def solve_ik(self, position: np.ndarray, orientation: np.ndarray) -> dict[str, float] | None:
        """Joint angles reaching the endpoint pose in ``base``, or ``None`` when unreachable."""

    @abc.abstractmethod
    def move_to_joints(
        self,
        joints: dict[str, float],
        timeout_s: float = MOVE_TIMEOUT_S,
        tolerance: float = JOINT_TOLERANCE_RAD,
    ) -> bool:
        """Command the joints until all are within ``tolerance`` (True) or ``timeout_s`` passes (False)."""

    @abc.abstractmethod
    def set_speed_ratio(self, ratio: float) -> None:
        """Joint moves from now on at ``ratio`` (0, 1] of each joint's maximum speed (the SDK's
        ``set_joint_position_speed``; :data:`DEFAULT_SPEED_RATIO` until changed)."""

    @abc.abstractmethod
    def gripper_calibrate(self, timeout_s: float = 10.0) -> None:
        """Calibrate the electric gripper (required before ``go``)."""

    @abc.abstractmethod
    def gripper_go(self, position: float, timeout_s: float = 5.0) -> None:
        """Move the fingers to ``position`` (0 closed ... 100 open) and wait until they stop."""

    def gripper_open(self, timeout_s: float = 5.0) -> None:
        self.gripper_go(GRIPPER_OPEN, timeout_s)

    def gripper_close(self, timeout_s: float = 5.0) -> None:
        self.gripper_go(GRIPPER_CLOSED, timeout_s)

    def close(self) -> None:  # noqa: B027 -- optional hook, not abstract
        """Release connections; the default does nothing."""

    def __enter__(self) -> BaxterBackend:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
