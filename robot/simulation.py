"""A simulated Baxter in PyBullet: the SDK's URDF with electric gripper, a table, objects, a camera.

The robot is ``baxter_description`` from PyPI's ``example-robot-data`` (``package://`` paths
rewritten to the installed copy).  The camera is the calibration's: a fixed camera
(``extrinsic.mode: fixed``) or the hand camera (``hand_eye``, composed with the simulated
endpoint pose), with the calibration's intrinsics -- so the pose maths is checked against
what the renderer really draws.  Objects are PyBullet's ``random_urdfs``; the pick run uses
the held-out indices ``HELD_OUT`` (never rendered for training anywhere in this project).
"""

from __future__ import annotations

import contextlib
import importlib.metadata
import logging
import math
import os
import re
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pybullet as pb
import pybullet_data

from robot.backends.base import JOINT_TOLERANCE_RAD, BaxterBackend, Pose, RobotError, RobotState, joint_names
from robot.calibration import Calibration
from robot.transforms import invert_transform

__all__ = ["baxter_urdf", "SimWorld", "SimBaxter", "HELD_OUT", "SimObject"]

LOG = logging.getLogger(__name__)
URDF_IN_WHEEL = "cmeel.prefix/share/example-robot-data/robots/baxter_description/urdf/baxter.urdf"
PACKAGE_PREFIX = "package://example-robot-data/robots/baxter_description"
HIDDEN_VISUALS = (
    r'<visual>\s*<origin[^>]*/>\s*<geometry>\s*<mesh filename="[^"]*/(PEDESTAL|base_link|H0|H1)\.DAE"/>'
    r"\s*</geometry>.*?</visual>"
)
HELD_OUT = range(900, 1000)  # random_urdfs indices used for the pick evaluation
TIME_STEP = 1.0 / 240.0
SOLVER_ITERATIONS = 50
ARM_FORCE = 300.0
ARM_MAX_VELOCITY = 0.6  # rad/s; faster lifts shake light objects loose
FINGER_FORCE = 20.0
FINGER_TRAVEL_M = 0.020833
FINGER_FRICTION = 1.0
GEAR_ERP = 0.1
GEAR_FORCE = 100.0
FINGER_STOPPED = 1e-4  # m/s
IK_ITERATIONS = 200
IK_RESIDUAL = 1e-4
IK_ACCEPT_M = 0.01
IK_ACCEPT_RAD = 0.05
TABLE_HALF = (0.30, 0.40, 0.02)
TABLE_RGBA = (0.55, 0.45, 0.35, 1.0)
NEAR, FAR = 0.02, 3.0
SETTLE_STEPS = 240
OBJECT_MAX_SHORT_SIDE = 0.045
OBJECT_SCALE = 0.5
DROP_HEIGHT = 0.05
HOME_POSITION = (0.45, 0.75, 0.10)  # out of the fixed camera's view
VISION_HEIGHT = 0.35  # hand camera: endpoint this far above the table centre


def baxter_urdf(cache_dir: Path | None = None) -> Path:
    """A Baxter URDF with absolute mesh paths, from the installed ``example-robot-data``."""
    try:
        src = Path(importlib.metadata.distribution("example-robot-data").locate_file(URDF_IN_WHEEL))
    except importlib.metadata.PackageNotFoundError as e:
        raise RobotError("the simulated Baxter needs PyPI's example-robot-data (pip install example-robot-data)") from e
    if not src.exists():
        raise RobotError(f"baxter URDF missing from example-robot-data: {src}")
    root = src.parent.parent
    out_dir = cache_dir or Path(tempfile.mkdtemp(prefix="baxter-urdf-"))
    out = out_dir / "baxter.urdf"
    text = src.read_text().replace(PACKAGE_PREFIX, str(root))
    # the pedestal, torso and head meshes (~10 MB of COLLADA) never face the table camera: their
    # visuals are dropped (collision shapes kept), which halves loading and rendering time
    text = re.sub(HIDDEN_VISUALS, "", text, flags=re.S)
    out.write_text(text)
    return out


@contextlib.contextmanager
def _stdout_to_stderr():
    """PyBullet's C code prints URDF warnings on stdout: keep stdout clean for JSON output."""
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        os.dup2(2, 1)
        yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)


def _gl_view_matrix(base_from_camera: np.ndarray) -> list[float]:
    """Optical camera pose (x right, y down, z forward) -> OpenGL view matrix (column-major)."""
    gl = base_from_camera.copy()
    gl[:3, 1] *= -1  # OpenGL camera: y up, looking along -z
    gl[:3, 2] *= -1
    return invert_transform(gl).T.reshape(-1).tolist()


def _gl_projection(calib: Calibration) -> list[float]:
    """Intrinsics -> OpenGL projection (column-major), principal point included."""
    c = calib.camera
    w, h = c.width, c.height
    m = np.zeros((4, 4))
    m[0, 0] = 2 * c.fx / w
    m[1, 1] = 2 * c.fy / h
    m[0, 2] = 1 - 2 * c.cx / w
    m[1, 2] = 2 * c.cy / h - 1
    m[2, 2] = -(FAR + NEAR) / (FAR - NEAR)
    m[2, 3] = -2 * FAR * NEAR / (FAR - NEAR)
    m[3, 2] = -1
    return m.T.reshape(-1).tolist()


@dataclass
class SimObject:
    body: int
    index: int
    rest_z: float


class SimWorld:
    """PyBullet world: Baxter (fixed base at the ``base`` frame), a table, objects, the camera."""

    def __init__(self, calib: Calibration, seed: int = 0) -> None:
        self.calib = calib
        self.rng = np.random.default_rng(seed)
        self.client = pb.connect(pb.DIRECT)
        c = self.client
        pb.setAdditionalSearchPath(pybullet_data.getDataPath(), physicsClientId=c)
        pb.setGravity(0, 0, -9.81, physicsClientId=c)
        pb.setTimeStep(TIME_STEP, physicsClientId=c)
        pb.setPhysicsEngineParameter(numSolverIterations=SOLVER_ITERATIONS, physicsClientId=c)
        self._urdf_dir = tempfile.TemporaryDirectory(prefix="baxter-urdf-")
        with _stdout_to_stderr():
            self.robot = pb.loadURDF(
                str(baxter_urdf(Path(self._urdf_dir.name))),
                useFixedBase=True,
                flags=pb.URDF_USE_INERTIA_FROM_FILE,
                physicsClientId=c,
            )
        self.joint_index: dict[str, int] = {}
        self.link_index: dict[str, int] = {}
        for i in range(pb.getNumJoints(self.robot, physicsClientId=c)):
            info = pb.getJointInfo(self.robot, i, physicsClientId=c)
            self.joint_index[info[1].decode()] = i
            self.link_index[info[12].decode()] = i
        self.movable = [
            i
            for i in range(pb.getNumJoints(self.robot, physicsClientId=c))
            if pb.getJointInfo(self.robot, i, physicsClientId=c)[2] != pb.JOINT_FIXED
        ]
        self.table_top = calib.table_height
        centre = self._table_centre()
        shape = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=TABLE_HALF, physicsClientId=c)
        visual = pb.createVisualShape(pb.GEOM_BOX, halfExtents=TABLE_HALF, rgbaColor=TABLE_RGBA, physicsClientId=c)
        self.table = pb.createMultiBody(
            0, shape, visual, [centre[0], centre[1], self.table_top - TABLE_HALF[2]], physicsClientId=c
        )
        self.objects: list[SimObject] = []

    def _table_centre(self) -> np.ndarray:
        """Where objects go: under the fixed camera's optical axis, or the workspace centre (hand camera)."""
        if self.calib.hand_eye:
            ws = self.calib.workspace
            return np.array([(ws.min[0] + ws.max[0]) / 2, (ws.min[1] + ws.max[1]) / 2, self.table_top])
        from robot.pose import backproject_plane

        cam = self.calib.camera
        t = self.calib.base_from_camera()
        return backproject_plane(cam, t, np.array([[cam.cx, cam.cy]]), self.table_top)[0]

    def link_pose(self, link: str) -> Pose:
        st = pb.getLinkState(
            self.robot, self.link_index[link], computeForwardKinematics=True, physicsClientId=self.client
        )
        return np.array(st[4]), np.array(st[5])

    def camera_pose(self) -> np.ndarray:
        ep = self.link_pose(f"{self.calib.pick.limb}_gripper") if self.calib.hand_eye else None
        return self.calib.base_from_camera(ep)

    def render(self) -> tuple[np.ndarray, np.ndarray, Pose | None]:
        """RGB (H, W, 3) uint8, depth along the optical axis (H, W) metres, endpoint pose if hand camera."""
        cam = self.calib.camera
        ep = self.link_pose(f"{self.calib.pick.limb}_gripper") if self.calib.hand_eye else None
        _, _, rgba, zbuf, _ = pb.getCameraImage(
            cam.width,
            cam.height,
            _gl_view_matrix(self.calib.base_from_camera(ep)),
            _gl_projection(self.calib),
            renderer=pb.ER_TINY_RENDERER,
            physicsClientId=self.client,
        )
        rgb = np.asarray(rgba, dtype=np.uint8).reshape(cam.height, cam.width, 4)[:, :, :3].copy()
        zb = np.asarray(zbuf, dtype=np.float64).reshape(cam.height, cam.width)
        depth = FAR * NEAR / (FAR - (FAR - NEAR) * zb)
        return rgb, depth.astype(np.float32), ep

    def segmentation(self) -> np.ndarray:
        """Body unique id per pixel (H, W) int (-1: background) as the calibrated camera sees it now."""
        cam = self.calib.camera
        ep = self.link_pose(f"{self.calib.pick.limb}_gripper") if self.calib.hand_eye else None
        *_, seg = pb.getCameraImage(
            cam.width,
            cam.height,
            _gl_view_matrix(self.calib.base_from_camera(ep)),
            _gl_projection(self.calib),
            renderer=pb.ER_TINY_RENDERER,
            physicsClientId=self.client,
        )
        return np.asarray(seg, dtype=np.int64).reshape(cam.height, cam.width)

    def table_centre(self) -> np.ndarray:
        """Where objects go (base frame, on the table surface): see :meth:`_table_centre`."""
        return self._table_centre()

    def step(self, n: int = 1) -> None:
        for _ in range(n):
            pb.stepSimulation(physicsClientId=self.client)

    def clear_objects(self) -> None:
        for o in self.objects:
            pb.removeBody(o.body, physicsClientId=self.client)
        self.objects = []

    def spawn_object(self, index: int, spread_m: float = 0.05, path: str | None = None) -> SimObject:
        """Drop ``random_urdfs/<index>`` (or ``path``) near the view centre, scaled to fit; settle."""
        c = self.client
        path = path or f"random_urdfs/{index:03d}/{index:03d}.urdf"
        centre = self._table_centre()
        xy = centre[:2] + self.rng.uniform(-spread_m, spread_m, 2)
        orn = pb.getQuaternionFromEuler([0, 0, self.rng.uniform(-math.pi, math.pi)])
        scale = OBJECT_SCALE
        body = pb.loadURDF(
            path, [xy[0], xy[1], self.table_top + DROP_HEIGHT], orn, globalScaling=scale, physicsClientId=c
        )
        lo, hi = pb.getAABB(body, physicsClientId=c)
        short = min(hi[0] - lo[0], hi[1] - lo[1])
        if short > OBJECT_MAX_SHORT_SIDE:
            pb.removeBody(body, physicsClientId=c)
            scale *= OBJECT_MAX_SHORT_SIDE / short
            body = pb.loadURDF(
                path,
                [xy[0], xy[1], self.table_top + DROP_HEIGHT],
                orn,
                globalScaling=scale,
                physicsClientId=c,
            )
        lo, _ = pb.getAABB(body, physicsClientId=c)
        pos, _ = pb.getBasePositionAndOrientation(body, physicsClientId=c)
        pb.resetBasePositionAndOrientation(
            body, [pos[0], pos[1], pos[2] - (lo[2] - self.table_top) + 0.002], orn, physicsClientId=c
        )
        pb.changeDynamics(
            body,
            -1,
            mass=float(self.rng.uniform(0.05, 0.2)),
            lateralFriction=float(self.rng.uniform(0.7, 1.0)),
            physicsClientId=c,
        )
        self.step(SETTLE_STEPS)
        z = pb.getBasePositionAndOrientation(body, physicsClientId=c)[0][2]
        obj = SimObject(body, index, z)
        self.objects.append(obj)
        return obj

    def object_height_gain(self, obj: SimObject) -> float:
        """How far the object's base is above where it rested (m)."""
        return pb.getBasePositionAndOrientation(obj.body, physicsClientId=self.client)[0][2] - obj.rest_z

    def close(self) -> None:
        if pb.isConnected(self.client):
            pb.disconnect(self.client)
        self._urdf_dir.cleanup()


class SimBaxter(BaxterBackend):
    """The :class:`BaxterBackend` interface on a :class:`SimWorld` (IK: PyBullet's, checked by FK)."""

    def __init__(self, world: SimWorld, limb: str = "left") -> None:
        self.world = world
        self.limb = limb
        self.client = world.client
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
            pb.changeDynamics(
                world.robot,
                world.link_index[link],
                lateralFriction=FINGER_FRICTION,
                physicsClientId=self.client,
            )
        # Baxter's fingers are coupled (URDF mimic, multiplier -1): a gear constraint does it here
        gear = pb.createConstraint(
            world.robot,
            self.fingers[0],
            world.robot,
            self.fingers[1],
            pb.JOINT_GEAR,
            [0, 1, 0],
            [0, 0, 0],
            [0, 0, 0],
            physicsClientId=self.client,
        )
        pb.changeConstraint(gear, gearRatio=1, erp=GEAR_ERP, maxForce=GEAR_FORCE, physicsClientId=self.client)
        pb.setJointMotorControl2(
            world.robot,
            self.fingers[1],
            pb.VELOCITY_CONTROL,
            targetVelocity=0,
            force=0,
            physicsClientId=self.client,
        )
        self._enabled = False
        self._calibrated = False
        self.motions = 0  # commanded arm and gripper motions (go_home's teleport is not one)
        self._gripper_target = 100.0
        self._set_fingers(100.0)
        self.go_home()

    def _joint(self, name: str) -> float:
        return pb.getJointState(self.world.robot, self.world.joint_index[name], physicsClientId=self.client)[0]

    def _set_fingers(self, percent: float) -> None:
        q = float(np.clip(percent, 0, 100)) / 100 * FINGER_TRAVEL_M
        pb.setJointMotorControl2(
            self.world.robot,
            self.fingers[0],
            pb.POSITION_CONTROL,
            targetPosition=q,
            force=FINGER_FORCE,
            physicsClientId=self.client,
        )

    def go_home(self) -> None:
        """Teleport the arm, gripper down, out of the fixed camera's view -- or, for a hand camera,
        to the vision pose ``VISION_HEIGHT`` above the table centre."""
        if self.world.calib.hand_eye:
            target = self.world._table_centre() + np.array([0.0, 0.0, VISION_HEIGHT])
        else:
            target = np.array(HOME_POSITION)
        sol = self.solve_ik(target, np.array([0.0, 1.0, 0.0, 0.0]))
        if sol is None:
            raise RobotError("simulated Baxter: home pose unreachable")
        for name, v in sol.items():
            pb.resetJointState(self.world.robot, self.world.joint_index[name], v, physicsClientId=self.client)
        self._hold(sol)

    def _hold(self, joints: dict[str, float]) -> None:
        for name, target in joints.items():
            pb.setJointMotorControl2(
                self.world.robot,
                self.world.joint_index[name],
                pb.POSITION_CONTROL,
                targetPosition=target,
                force=ARM_FORCE,
                maxVelocity=ARM_MAX_VELOCITY,
                physicsClientId=self.client,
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
        c = self.client
        saved = [pb.getJointState(self.world.robot, i, physicsClientId=c)[0] for i in self.movable_arm()]
        sol = pb.calculateInverseKinematics(
            self.world.robot,
            self.ee,
            list(map(float, position)),
            list(map(float, orientation)),
            maxNumIterations=IK_ITERATIONS,
            residualThreshold=IK_RESIDUAL,
            physicsClientId=c,
        )
        by_name = dict(
            zip(
                [pb.getJointInfo(self.world.robot, i, physicsClientId=c)[1].decode() for i in self.world.movable],
                sol,
                strict=True,
            )
        )
        joints = {n: float(by_name[n]) for n in self.arm}
        # verify with forward kinematics, then restore the arm
        for n, v in joints.items():
            pb.resetJointState(self.world.robot, self.world.joint_index[n], v, physicsClientId=c)
        p, q = self.endpoint_pose()
        for i, v in zip(self.movable_arm(), saved, strict=True):
            pb.resetJointState(self.world.robot, i, v, physicsClientId=c)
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
            q, v = pb.getJointState(self.world.robot, self.fingers[0], physicsClientId=self.client)[:2]
            if abs(q - target) < 1e-4:
                return
            still = still + 1 if abs(v) < FINGER_STOPPED else 0
            if still > 10:
                return  # stopped on an object
