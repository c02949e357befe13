"""Baxter over ROS 1, written once against a small transport (rosbridge JSON or rospy).

Topics and services are the Baxter SDK's: enable through ``/robot/set_super_enable``
until ``/robot/state`` reports enabled; IK through
``/ExternalTools/<limb>/PositionKinematicsNode/IKService`` (``SolvePositionIK``, seed mode
AUTO, frame ``base``); ``JointCommand`` in POSITION mode on
``/robot/limb/<limb>/joint_command``, republished at 100 Hz until every joint is within
tolerance or the timeout passes; the electric gripper through ``EndEffectorCommand`` on
``/robot/end_effector/<limb>_gripper/command`` (``calibrate`` first, then ``go`` with
``{"position": p}``), its hardware id read from the gripper's state topic.
"""

from __future__ import annotations

import base64
import json
import logging
import threading
import time
from collections.abc import Callable
from typing import Protocol

import numpy as np

from robot.backends.base import (
    JOINT_TOLERANCE_RAD,
    MOVE_TIMEOUT_S,
    BaxterBackend,
    Pose,
    RobotError,
    RobotState,
    RobotUnavailable,
    joint_names,
)

__all__ = ["RosTransport", "BaxterRos", "topics"]

LOG = logging.getLogger(__name__)
COMMAND_RATE_HZ = 100.0
ENABLE_RATE_HZ = 10.0
STATE_TIMEOUT_S = 5.0
IK_TIMEOUT_S = 5.0
SEED_AUTO = 0
RESULT_INVALID = 0
POSITION_MODE = 1
GRIPPER_TOLERANCE = 2.0  # percent
SENDER = "/grasp_robot_client"
POLL_S = 0.01


class RosTransport(Protocol):
    """What :class:`BaxterRos` needs from a ROS connection; messages are plain dicts."""

    def publish(self, topic: str, msg_type: str, msg: dict) -> None: ...

    def subscribe(self, topic: str, msg_type: str, callback: Callable[[dict], None]) -> None: ...

    def call_service(self, name: str, srv_type: str, request: dict, timeout_s: float) -> dict: ...

    def close(self) -> None: ...


def topics(limb: str) -> dict[str, tuple[str, str]]:
    """Name -> (ROS name, type) of every topic and service the client uses."""
    return {
        "enable": ("/robot/set_super_enable", "std_msgs/Bool"),
        "state": ("/robot/state", "baxter_core_msgs/AssemblyState"),
        "joint_states": ("/robot/joint_states", "sensor_msgs/JointState"),
        "endpoint": (f"/robot/limb/{limb}/endpoint_state", "baxter_core_msgs/EndpointState"),
        "joint_command": (f"/robot/limb/{limb}/joint_command", "baxter_core_msgs/JointCommand"),
        "speed_ratio": (f"/robot/limb/{limb}/set_speed_ratio", "std_msgs/Float64"),
        "gripper_state": (f"/robot/end_effector/{limb}_gripper/state", "baxter_core_msgs/EndEffectorState"),
        "gripper_command": (
            f"/robot/end_effector/{limb}_gripper/command",
            "baxter_core_msgs/EndEffectorCommand",
        ),
        "ik": (f"/ExternalTools/{limb}/PositionKinematicsNode/IKService", "baxter_core_msgs/SolvePositionIK"),
        "camera": (f"/cameras/{limb}_hand_camera/image", "sensor_msgs/Image"),
    }


def _uint8_array(value) -> list[int]:
    """``uint8[]`` as rosbridge sends it (base64 text) or as rospy gives it (bytes / list)."""
    if isinstance(value, str):
        return list(base64.b64decode(value))
    return list(value)


class BaxterRos(BaxterBackend):
    """A Baxter limb through a :class:`RosTransport`."""

    def __init__(
        self,
        transport: RosTransport,
        limb: str = "left",
        state_timeout_s: float = STATE_TIMEOUT_S,
        rate_hz: float = COMMAND_RATE_HZ,
    ) -> None:
        self.transport = transport
        self.limb = limb
        self.names = topics(limb)
        self.rate_hz = rate_hz
        self.state_timeout_s = state_timeout_s
        self._cond = threading.Condition()
        self._assembly: dict | None = None
        self._joints: dict[str, float] = {}
        self._endpoint: dict | None = None
        self._gripper: dict | None = None
        self._sequence = 0
        for key, handler in (
            ("state", self._on_state),
            ("joint_states", self._on_joints),
            ("endpoint", self._on_endpoint),
            ("gripper_state", self._on_gripper),
        ):
            topic, mtype = self.names[key]
            transport.subscribe(topic, mtype, handler)

    # --- subscriptions --------------------------------------------------------------------------
    def _on_state(self, msg: dict) -> None:
        with self._cond:
            self._assembly = msg
            self._cond.notify_all()

    def _on_joints(self, msg: dict) -> None:
        with self._cond:
            self._joints.update(zip(msg["name"], (float(p) for p in msg["position"]), strict=False))
            self._cond.notify_all()

    def _on_endpoint(self, msg: dict) -> None:
        with self._cond:
            self._endpoint = msg
            self._cond.notify_all()

    def _on_gripper(self, msg: dict) -> None:
        with self._cond:
            self._gripper = msg
            self._cond.notify_all()

    def _wait(
        self,
        predicate: Callable[[], bool],
        timeout_s: float,
        what: str,
        exc: type[RobotError] = RobotUnavailable,
    ) -> None:
        with self._cond:
            if not self._cond.wait_for(predicate, timeout=timeout_s):
                raise exc(f"{what} within {timeout_s} s")

    def _publish(self, key: str, msg: dict) -> None:
        topic, mtype = self.names[key]
        self.transport.publish(topic, mtype, msg)

    # --- interface -------------------------------------------------------------------------------
    def enable(self, timeout_s: float = 5.0) -> None:
        self._wait(lambda: self._assembly is not None, self.state_timeout_s, "no /robot/state received")
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            with self._cond:
                if self._assembly and self._assembly.get("enabled"):
                    return
                if self._assembly and self._assembly.get("stopped"):
                    raise RobotError("robot is e-stopped; release the e-stop before enabling")
            self._publish("enable", {"data": True})
            with self._cond:
                self._cond.wait_for(
                    lambda: bool(self._assembly and self._assembly.get("enabled")),
                    timeout=1.0 / ENABLE_RATE_HZ,
                )
        raise RobotError(f"robot not enabled within {timeout_s} s")

    def state(self) -> RobotState:
        self._wait(
            lambda: self._assembly is not None and self._gripper is not None,
            self.state_timeout_s,
            "no robot / gripper state received",
        )
        with self._cond:
            a, g = dict(self._assembly), dict(self._gripper)
            joints = dict(self._joints)
        return RobotState(
            enabled=bool(a.get("enabled")),
            gripper_calibrated=g.get("calibrated") == 1,
            gripper_ready=g.get("ready") == 1,
            gripper_position=float(g.get("position", 0.0)),
            gripping=g.get("gripping") == 1,
            error=bool(a.get("error")) or g.get("error") == 1,
            joints=joints,
        )

    def endpoint_pose(self) -> Pose:
        self._wait(lambda: self._endpoint is not None, self.state_timeout_s, "no endpoint_state received")
        with self._cond:
            p = self._endpoint["pose"]
        pos, q = p["position"], p["orientation"]
        return np.array([pos["x"], pos["y"], pos["z"]]), np.array([q["x"], q["y"], q["z"], q["w"]])

    def solve_ik(self, position: np.ndarray, orientation: np.ndarray) -> dict[str, float] | None:
        x, y, z = (float(v) for v in position)
        qx, qy, qz, qw = (float(v) for v in orientation)
        now = time.time_ns()
        pose = {
            "header": {"seq": 0, "stamp": {"secs": now // 10**9, "nsecs": now % 10**9}, "frame_id": "base"},
            "pose": {
                "position": {"x": x, "y": y, "z": z},
                "orientation": {"x": qx, "y": qy, "z": qz, "w": qw},
            },
        }
        name, stype = self.names["ik"]
        resp = self.transport.call_service(
            name, stype, {"pose_stamp": [pose], "seed_angles": [], "seed_mode": SEED_AUTO}, IK_TIMEOUT_S
        )
        valid = list(resp.get("isValid", []))
        result = _uint8_array(resp.get("result_type", []))
        if not valid or not valid[0] or (result and result[0] == RESULT_INVALID):
            return None
        js = resp["joints"][0]
        return dict(zip(js["name"], (float(v) for v in js["position"]), strict=True))

    def move_to_joints(
        self,
        joints: dict[str, float],
        timeout_s: float = MOVE_TIMEOUT_S,
        tolerance: float = JOINT_TOLERANCE_RAD,
    ) -> bool:
        unknown = set(joints) - set(joint_names(self.limb))
        if unknown:
            raise RobotError(f"not joints of the {self.limb} limb: {sorted(unknown)}")
        names = list(joints)
        target = np.array([joints[n] for n in names])
        cmd = {"mode": POSITION_MODE, "command": [float(v) for v in target], "names": names}
        period = 1.0 / self.rate_hz
        deadline = time.monotonic() + timeout_s
        while True:
            with self._cond:
                current = np.array([self._joints.get(n, np.nan) for n in names])
            if np.all(np.abs(current - target) <= tolerance):
                return True
            if time.monotonic() >= deadline:
                LOG.warning(
                    "joint move timed out after %.1f s (max error %.4f rad)",
                    timeout_s,
                    float(np.nanmax(np.abs(current - target))) if np.isfinite(current).any() else np.nan,
                )
                return False
            self._publish("joint_command", cmd)
            time.sleep(period)

    def set_speed_ratio(self, ratio: float) -> None:
        if not 0 < ratio <= 1:
            raise RobotError(f"speed ratio {ratio} outside (0, 1]")
        self._publish("speed_ratio", {"data": float(ratio)})

    def _gripper_command(self, command: str, args: dict | None = None) -> None:
        self._wait(lambda: self._gripper is not None, self.state_timeout_s, "no gripper state received")
        with self._cond:
            gid = int(self._gripper["id"])
        self._sequence += 1
        self._publish(
            "gripper_command",
            {
                "id": gid,
                "command": command,
                "args": json.dumps(args) if args else "",
                "sender": SENDER,
                "sequence": self._sequence,
            },
        )

    def gripper_calibrate(self, timeout_s: float = 10.0) -> None:
        self._gripper_command("calibrate")
        self._wait(
            lambda: (
                self._gripper is not None and self._gripper.get("calibrated") == 1 and self._gripper.get("ready") == 1
            ),
            timeout_s,
            "gripper not calibrated and ready",
            RobotError,
        )

    def gripper_go(self, position: float, timeout_s: float = 5.0) -> None:
        with self._cond:
            calibrated = self._gripper is not None and self._gripper.get("calibrated") == 1
        if not calibrated:
            raise RobotError("gripper not calibrated: calibrate it first")
        p = float(np.clip(position, 0.0, 100.0))
        seq_before = self._sequence
        self._gripper_command("go", {"position": p})

        def settled() -> bool:
            g = self._gripper
            if g is None or g.get("command_sequence", seq_before + 1) <= seq_before or g.get("moving") == 1:
                return False
            return abs(float(g.get("position", -1)) - p) <= GRIPPER_TOLERANCE or g.get("gripping") == 1

        self._wait(settled, timeout_s, f"gripper did not reach {p:.0f} %", RobotError)

    def close(self) -> None:
        self.transport.close()
