"""A kinematic stand-in for a Baxter's ROS interface (messages as rosbridge-shaped dicts).

It does what the SDK-facing side of a real Baxter does, at the level the client can
observe: enables when ``set_super_enable`` is true, answers ``SolvePositionIK`` (a
reach check and deterministic joint solutions; the endpoint pose follows once the joints
reach a solution), moves joints a fraction of the way per ``JointCommand`` (so commands
must be republished until within tolerance), and runs an electric gripper that must be
calibrated before ``go`` and stops on an object if one is placed between the fingers.
Every received command is kept in :attr:`FakeBaxter.log`.
"""

from __future__ import annotations

import base64
import json
import math
import threading
import time
from collections.abc import Callable

import numpy as np

from robot.backends.base import DEFAULT_SPEED_RATIO, joint_names
from robot.backends.baxter_ros import topics

__all__ = ["FakeBaxter", "GRIPPER_ID"]

GRIPPER_ID = 65538
TICK_HZ = 50.0
STEP_FRACTION = 0.35  # of the remaining joint error, per JointCommand
MIN_STEP_RAD = 0.01
REACH_M = 1.1
SHOULDER = {"left": np.array([0.064, 0.259, 0.13]), "right": np.array([0.064, -0.259, 0.13])}
GRIPPER_SPEED = 400.0  # percent per second
CALIBRATION_S = 0.2
RESULT_SEED_CURRENT = 2
SOLUTION_MATCH_RAD = 0.01  # the client stops within 0.0087 rad
CAMERA_SIZE = (48, 64)  # rows, columns


def _stamp() -> dict:
    t = time.time_ns()
    return {"secs": t // 10**9, "nsecs": t % 10**9}


class FakeBaxter:
    """Emulated robot state; ``publish(topic, type, msg)`` sends state to the client side."""

    def __init__(self, publish: Callable[[str, str, dict], None] | None = None) -> None:
        self.publish = publish or (lambda *_: None)
        self.lock = threading.RLock()
        self.enabled = False
        self.stopped = False
        self.joints = {n: 0.0 for limb in ("left", "right") for n in joint_names(limb)}
        self.endpoint = {
            limb: {
                "position": {"x": 0.58, "y": 0.18 if limb == "left" else -0.18, "z": 0.10},
                "orientation": {"x": 0.0, "y": 1.0, "z": 0.0, "w": 0.0},
            }
            for limb in SHOULDER
        }
        self.solutions: dict[str, list[tuple[np.ndarray, dict]]] = {"left": [], "right": []}
        self.gripper = {
            limb: {
                "calibrated": 0,
                "ready": 0,
                "moving": 0,
                "gripping": 0,
                "missed": 0,
                "error": 0,
                "position": 0.0,
                "target": None,
                "calibrating_until": 0.0,
                "command_sequence": 0,
                "command": "",
                "command_sender": "",
            }
            for limb in SHOULDER
        }
        self.object_percent: dict[str, float | None] = {"left": None, "right": None}
        self.speed_ratio = {limb: DEFAULT_SPEED_RATIO for limb in SHOULDER}
        self.log: list[tuple[str, dict]] = []
        self.errors: list[str] = []
        self.camera_frames = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    # --- lifecycle -----------------------------------------------------------------------------
    def start(self) -> FakeBaxter:
        self._thread = threading.Thread(target=self._loop, name="fake-baxter", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread:
            self._thread.join(2.0)

    def _loop(self) -> None:
        period = 1.0 / TICK_HZ
        while not self._stop.wait(period):
            self.tick(period)

    # --- inputs (topics / services the client uses) ---------------------------------------------
    def handles(self) -> dict[str, Callable[[dict], None]]:
        """Topic -> handler for the topics the client publishes."""
        out = {topics("left")["enable"][0]: self.on_enable}
        for limb in SHOULDER:
            t = topics(limb)
            out[t["joint_command"][0]] = lambda m, limb=limb: self.on_joint_command(limb, m)
            out[t["gripper_command"][0]] = lambda m, limb=limb: self.on_gripper_command(limb, m)
            out[t["speed_ratio"][0]] = lambda m, limb=limb: self.on_speed_ratio(limb, m)
        return out

    def services(self) -> dict[str, Callable[[dict], dict]]:
        """Service name -> handler (request dict -> response dict)."""
        return {topics(limb)["ik"][0]: (lambda req, limb=limb: self.solve_ik(limb, req)) for limb in SHOULDER}

    def on_enable(self, msg: dict) -> None:
        with self.lock:
            self.log.append(("enable", msg))
            if not self.stopped:
                self.enabled = bool(msg["data"])

    def on_joint_command(self, limb: str, msg: dict) -> None:
        with self.lock:
            self.log.append((f"{limb}/joint_command", msg))
            if msg["mode"] != 1:
                self.errors.append(f"unsupported joint command mode {msg['mode']}")
                return
            if not self.enabled:
                self.errors.append("joint command while disabled")
                return
            for name, target in zip(msg["names"], msg["command"], strict=True):
                if name not in joint_names(limb):
                    self.errors.append(f"joint {name} not on the {limb} limb")
                    continue
                err = target - self.joints[name]
                frac = STEP_FRACTION * self.speed_ratio[limb] / DEFAULT_SPEED_RATIO
                step = math.copysign(min(abs(err), max(MIN_STEP_RAD, frac * abs(err))), err)
                self.joints[name] += step
            self._update_endpoint(limb)

    def on_speed_ratio(self, limb: str, msg: dict) -> None:
        """The SDK's joint position speed ratio: joint commands step this much slower or faster."""
        with self.lock:
            self.log.append((f"{limb}/speed_ratio", msg))
            if not 0 < float(msg["data"]) <= 1:
                self.errors.append(f"speed ratio {msg['data']} outside (0, 1]")
                return
            self.speed_ratio[limb] = float(msg["data"])

    def on_gripper_command(self, limb: str, msg: dict) -> None:
        with self.lock:
            self.log.append((f"{limb}/gripper_command", msg))
            g = self.gripper[limb]
            if int(msg["id"]) != GRIPPER_ID:
                self.errors.append(f"gripper command with id {msg['id']} != {GRIPPER_ID}")
                return
            g["command_sequence"], g["command"], g["command_sender"] = (
                msg["sequence"],
                msg["command"],
                msg["sender"],
            )
            if msg["command"] == "calibrate":
                g.update(calibrated=0, ready=0, moving=1, calibrating_until=time.monotonic() + CALIBRATION_S)
            elif msg["command"] == "go":
                if not g["calibrated"]:
                    g["error"] = 1
                    self.errors.append("gripper go before calibrate")
                    return
                g["target"] = float(np.clip(json.loads(msg["args"])["position"], 0.0, 100.0))
                g.update(moving=1, ready=0, gripping=0, missed=0)
            else:
                self.errors.append(f"unhandled gripper command {msg['command']!r}")

    def solve_ik(self, limb: str, req: dict) -> dict:
        with self.lock:
            self.log.append((f"{limb}/ik", req))
            joints, valid, result = [], [], []
            names = joint_names(limb)
            for ps in req["pose_stamp"]:
                p, q = ps["pose"]["position"], ps["pose"]["orientation"]
                pos = np.array([p["x"], p["y"], p["z"]])
                qn = math.sqrt(sum(q[k] ** 2 for k in "xyzw"))
                ok = (
                    ps["header"]["frame_id"] == "base"
                    and abs(qn - 1) < 1e-3
                    and np.linalg.norm(pos - SHOULDER[limb]) < REACH_M
                )
                sol = self._solution(limb, pos, q) if ok else np.zeros(len(names))
                if ok:
                    self.solutions[limb].append((sol, {"position": dict(p), "orientation": dict(q)}))
                joints.append(
                    {
                        "header": {"seq": 0, "stamp": _stamp(), "frame_id": ""},
                        "name": names,
                        "position": [float(v) for v in sol],
                        "velocity": [],
                        "effort": [],
                    }
                )
                valid.append(bool(ok))
                result.append(RESULT_SEED_CURRENT if ok else 0)
            return {
                "joints": joints,
                "isValid": valid,
                "result_type": base64.b64encode(bytes(result)).decode(),
            }

    @staticmethod
    def _solution(limb: str, pos: np.ndarray, q: dict) -> np.ndarray:
        """A deterministic joint vector standing in for the IK solution of a pose."""
        d = pos - SHOULDER[limb]
        yaw = 2 * math.atan2(q["z"], q["w"]) if abs(q["w"]) > 1e-9 else math.pi
        return np.array(
            [
                math.atan2(d[1], d[0]),
                -math.atan2(d[2], math.hypot(d[0], d[1])),
                0.1 * d[1],
                np.linalg.norm(d),
                0.2 * d[0],
                0.5 + d[2],
                math.remainder(yaw, 2 * math.pi),
            ]
        )

    def _update_endpoint(self, limb: str) -> None:
        cur = np.array([self.joints[n] for n in joint_names(limb)])
        for sol, pose in reversed(self.solutions[limb]):
            if np.all(np.abs(cur - sol) < SOLUTION_MATCH_RAD):
                self.endpoint[limb] = pose
                return

    # --- outputs -----------------------------------------------------------------------------------
    def tick(self, dt: float) -> None:
        """Advance the gripper and publish every state topic once."""
        with self.lock:
            now = time.monotonic()
            for limb, g in self.gripper.items():
                if g["calibrating_until"] and now >= g["calibrating_until"]:
                    g.update(calibrated=1, ready=1, moving=0, position=100.0, calibrating_until=0.0, error=0)
                if g["target"] is not None:
                    stop_at = self.object_percent[limb]
                    step = GRIPPER_SPEED * dt
                    err = g["target"] - g["position"]
                    g["position"] += math.copysign(min(abs(err), step), err)
                    if stop_at is not None and err < 0 and g["position"] <= stop_at:
                        g.update(position=stop_at, target=None, moving=0, ready=1, gripping=1)
                    elif abs(g["target"] - g["position"]) < 1e-6:
                        g.update(target=None, moving=0, ready=1, missed=int(g["target"] == 0.0))
            states = self._state_messages()
        for topic, mtype, msg in states:
            self.publish(topic, mtype, msg)

    def _state_messages(self) -> list[tuple[str, str, dict]]:
        t = topics("left")
        out = [
            (
                t["state"][0],
                t["state"][1],
                {
                    "ready": self.enabled,
                    "enabled": self.enabled,
                    "stopped": self.stopped,
                    "error": False,
                    "estop_button": 0,
                    "estop_source": 0,
                },
            ),
            (
                t["joint_states"][0],
                t["joint_states"][1],
                {
                    "header": {"seq": 0, "stamp": _stamp(), "frame_id": ""},
                    "name": list(self.joints),
                    "position": list(self.joints.values()),
                    "velocity": [0.0] * len(self.joints),
                    "effort": [0.0] * len(self.joints),
                },
            ),
        ]
        for limb in SHOULDER:
            tl = topics(limb)
            g = self.gripper[limb]
            out.append(
                (
                    tl["endpoint"][0],
                    tl["endpoint"][1],
                    {
                        "header": {"seq": 0, "stamp": _stamp(), "frame_id": "base"},
                        "pose": self.endpoint[limb],
                        "twist": {
                            "linear": {"x": 0.0, "y": 0.0, "z": 0.0},
                            "angular": {"x": 0.0, "y": 0.0, "z": 0.0},
                        },
                        "wrench": {
                            "force": {"x": 0.0, "y": 0.0, "z": 0.0},
                            "torque": {"x": 0.0, "y": 0.0, "z": 0.0},
                        },
                    },
                )
            )
            out.append(
                (
                    tl["gripper_state"][0],
                    tl["gripper_state"][1],
                    {
                        "timestamp": _stamp(),
                        "id": GRIPPER_ID,
                        "enabled": 1,
                        "calibrated": g["calibrated"],
                        "ready": g["ready"],
                        "moving": g["moving"],
                        "gripping": g["gripping"],
                        "missed": g["missed"],
                        "error": g["error"],
                        "reverse": 0,
                        "position": float(g["position"]),
                        "force": 30.0,
                        "state": "{}",
                        "command": g["command"],
                        "command_sender": g["command_sender"],
                        "command_sequence": int(g["command_sequence"]),
                    },
                )
            )
        return out

    def camera_image(self, limb: str = "left") -> dict:
        """A small ``rgb8`` ``sensor_msgs/Image`` whose first pixel encodes the frame counter."""
        rows, cols = CAMERA_SIZE
        self.camera_frames += 1
        img = np.zeros((rows, cols, 3), dtype=np.uint8)
        img[:, :, 1] = np.arange(cols, dtype=np.uint8)[None, :]
        img[0, 0, 0] = self.camera_frames % 256
        return {
            "header": {"seq": self.camera_frames, "stamp": _stamp(), "frame_id": f"{limb}_hand_camera"},
            "height": rows,
            "width": cols,
            "encoding": "rgb8",
            "is_bigendian": 0,
            "step": cols * 3,
            "data": base64.b64encode(img.tobytes()).decode(),
        }
