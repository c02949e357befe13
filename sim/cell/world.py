"""The simulated cell's world: ``sim``'s pybullet client with the SDK's Baxter, a table, objects, a camera.

The robot is ``baxter_description`` from PyPI's ``example-robot-data`` (``package://`` paths
rewritten to the installed copy).  The camera is the calibration's: a fixed camera
(``extrinsic.mode: fixed``) or the hand camera (``hand_eye``, composed with the simulated
endpoint pose), with the calibration's intrinsics -- so the pose maths is checked against
what the renderer really draws.  Objects are PyBullet's ``random_urdfs``; the pick run uses
the held-out ids ``sim.objects.EVAL_IDS`` (never rendered for training anywhere in this project).

What comes from ``sim``: the pybullet client (:class:`sim.scene.World`), the physics constants
(:mod:`sim.physics`), object URDFs (:class:`sim.objects.ObjectRef`), the settle loop
(:func:`sim.scene.settle`), the camera matrices and the render call (:class:`sim.camera.Camera`,
:func:`sim.scene.camera_image`).  What is the cell's own: the Baxter, its table and its drop rules.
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
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pybullet as pb

from robot.backends.base import Pose, RobotError
from robot.calibration import Calibration
from sim.camera import Camera, Intrinsics
from sim.objects import ObjectRef
from sim.physics import GRAVITY, SOLVER_ITERATIONS, TIME_STEP
from sim.scene import World, camera_image, settle

__all__ = ["baxter_urdf", "stdout_to_stderr", "SimWorld", "SimObject", "FINGER_TRAVEL_M"]

LOG = logging.getLogger(__name__)
URDF_IN_WHEEL = "cmeel.prefix/share/example-robot-data/robots/baxter_description/urdf/baxter.urdf"
PACKAGE_PREFIX = "package://example-robot-data/robots/baxter_description"
HIDDEN_VISUALS = (
    r'<visual>\s*<origin[^>]*/>\s*<geometry>\s*<mesh filename="[^"]*/(PEDESTAL|base_link|H0|H1)\.DAE"/>'
    r"\s*</geometry>.*?</visual>"
)
TABLE_HALF = (0.30, 0.40, 0.02)
TABLE_RGBA = (0.55, 0.45, 0.35, 1.0)
NEAR, FAR = 0.02, 3.0  # the cell camera's clipping planes (m)
DROP_SETTLE_STEPS = 240  # 1 s of simulated time after dropping one object
OBJECT_MAX_SHORT_SIDE = 0.045
OBJECT_SCALE = 0.5
DROP_HEIGHT = 0.05
# The electric gripper's extended narrow fingers as the URDF mounts them: 16 mm apart when closed (measured
# between the fingertips' collision shapes), each travelling 20.8 mm (its joints' limit), so 57.7 mm fully open
URDF_CLOSED_GAP_M = 0.016
FINGER_TRAVEL_M = 0.020833
OPENING_TOLERANCE_M = 0.001  # a calibration's opening range may differ from the fingers' travel by this
FINGER_JOINT = re.compile(
    r'(<joint name="[lr]_gripper_([lr])_finger_joint" type="prismatic">\s*<origin rpy="0 0 0" xyz="\S+ )(\S+)( )')


def baxter_urdf(cache_dir: Path | None = None, closed_gap: float = URDF_CLOSED_GAP_M) -> Path:
    """A Baxter URDF with absolute mesh paths, from the installed ``example-robot-data``.

    ``closed_gap`` (m): the fingers' gap when closed.  Other than the URDF's 16 mm, both fingers are mounted
    closer (or farther) by half the difference, with the same travel: a finger set of another width.
    """
    try:
        src = Path(importlib.metadata.distribution("example-robot-data").locate_file(URDF_IN_WHEEL))
    except importlib.metadata.PackageNotFoundError as e:
        raise RobotError(
            "the simulated Baxter needs PyPI's example-robot-data (the sim extra: pip install '.[sim]')"
        ) from e
    if not src.exists():
        raise RobotError(f"baxter URDF missing from example-robot-data: {src}")
    root = src.parent.parent
    out_dir = cache_dir or Path(tempfile.mkdtemp(prefix="baxter-urdf-"))
    out = out_dir / "baxter.urdf"
    text = src.read_text().replace(PACKAGE_PREFIX, str(root))
    # the pedestal, torso and head meshes (~10 MB of COLLADA) never face the table camera: their
    # visuals are dropped (collision shapes kept), which halves loading and rendering time
    text = re.sub(HIDDEN_VISUALS, "", text, flags=re.S)
    shift = (URDF_CLOSED_GAP_M - closed_gap) / 2  # each finger, towards the other

    def mount(m: re.Match) -> str:
        inward = -1.0 if m.group(2) == "l" else 1.0  # the left finger closes towards -y of the gripper
        return f"{m.group(1)}{float(m.group(3)) + inward * shift:.6f}{m.group(4)}"

    text, n = FINGER_JOINT.subn(mount, text)
    if n != 4:
        raise RobotError(f"baxter URDF: expected the 4 electric-gripper finger joints, found {n}")
    out.write_text(text)
    return out


@contextlib.contextmanager
def stdout_to_stderr() -> Iterator[None]:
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


@dataclass
class SimObject:
    """An object on the cell's table: its body, ``random_urdfs`` index (-1: a tool scene's) and resting height."""

    body: int
    index: int
    rest_z: float


class SimWorld:
    """Baxter (fixed base at the ``base`` frame), a table, objects and the calibrated camera, in a
    :class:`sim.scene.World`'s pybullet client (``p``).  Its fingers close to the calibration's
    ``gripper.min_opening`` (the URDF's own: 16 mm); the calibration's range must be their travel."""

    def __init__(self, calib: Calibration, seed: int = 0) -> None:
        g = calib.gripper
        if abs(g.max_opening - g.min_opening - 2 * FINGER_TRAVEL_M) > OPENING_TOLERANCE_M:
            raise RobotError(
                f"gripper: the simulated fingers travel {2 * FINGER_TRAVEL_M * 1000:.1f} mm, but the calibration "
                f"opens from {g.min_opening * 1000:.1f} to {g.max_opening * 1000:.1f} mm")
        self.calib = calib
        self.rng = np.random.default_rng(seed)
        with stdout_to_stderr():  # connecting with options prints "argv[0]=" on stdout
            self.scene = World()  # sim's client, pybullet_data on its search path; the cell builds its own bodies
        p = self.p = self.scene.p
        p.setGravity(0, 0, GRAVITY)
        p.setTimeStep(TIME_STEP)
        p.setPhysicsEngineParameter(numSolverIterations=SOLVER_ITERATIONS)
        self._urdf_dir = tempfile.TemporaryDirectory(prefix="baxter-urdf-")
        urdf = baxter_urdf(Path(self._urdf_dir.name), closed_gap=g.min_opening)  # fingers mounted to match
        with stdout_to_stderr():
            self.robot = p.loadURDF(str(urdf), useFixedBase=True, flags=pb.URDF_USE_INERTIA_FROM_FILE)
        self.joint_index: dict[str, int] = {}
        self.link_index: dict[str, int] = {}
        for i in range(p.getNumJoints(self.robot)):
            info = p.getJointInfo(self.robot, i)
            self.joint_index[info[1].decode()] = i
            self.link_index[info[12].decode()] = i
        self.movable = [
            i for i in range(p.getNumJoints(self.robot)) if p.getJointInfo(self.robot, i)[2] != pb.JOINT_FIXED
        ]
        self.table_top = calib.table_height
        centre = self.table_centre()
        shape = p.createCollisionShape(pb.GEOM_BOX, halfExtents=TABLE_HALF)
        visual = p.createVisualShape(pb.GEOM_BOX, halfExtents=TABLE_HALF, rgbaColor=TABLE_RGBA)
        self.table = p.createMultiBody(0, shape, visual, [centre[0], centre[1], self.table_top - TABLE_HALF[2]])
        c = calib.camera
        self.intrinsics = Intrinsics(c.width, c.height, c.fx, c.fy, c.cx, c.cy, NEAR, FAR)
        self.objects: list[SimObject] = []

    def table_centre(self) -> np.ndarray:
        """Where objects go (base frame, on the table surface): under the fixed camera's optical axis,
        or the workspace centre (hand camera)."""
        if self.calib.hand_eye:
            ws = self.calib.workspace
            return np.array([(ws.min[0] + ws.max[0]) / 2, (ws.min[1] + ws.max[1]) / 2, self.table_top])
        from robot.pose import backproject_plane

        cam = self.calib.camera
        t = self.calib.base_from_camera()
        return backproject_plane(cam, t, np.array([[cam.cx, cam.cy]]), self.table_top)[0]

    def link_pose(self, link: str) -> Pose:
        st = self.p.getLinkState(self.robot, self.link_index[link], computeForwardKinematics=True)
        return np.array(st[4]), np.array(st[5])

    def _endpoint(self) -> Pose | None:
        """The hand camera's endpoint pose now (``None`` for a fixed camera)."""
        return self.link_pose(f"{self.calib.pick.limb}_gripper") if self.calib.hand_eye else None

    def camera_pose(self) -> np.ndarray:
        return self.calib.base_from_camera(self._endpoint())

    def _camera_image(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, Pose | None]:
        """One render of the calibrated camera (plain projection: the calibration's pixel convention)."""
        ep = self._endpoint()
        t = self.calib.base_from_camera(ep)
        rgb, zbuf, seg = camera_image(self.p, Camera(self.intrinsics, t[:3, :3], t[:3, 3]), half_pixel=False)
        return rgb, zbuf, seg, ep

    def render(self) -> tuple[np.ndarray, np.ndarray, Pose | None]:
        """RGB (H, W, 3) uint8, depth along the optical axis (H, W) metres, endpoint pose if hand camera."""
        rgb, zbuf, _, ep = self._camera_image()
        return rgb, self.intrinsics.linearise_depth(zbuf), ep

    def segmentation(self) -> np.ndarray:
        """Body unique id per pixel (H, W) int (-1: background) as the calibrated camera sees it now."""
        return self._camera_image()[2]

    def step(self, n: int = 1) -> None:
        self.scene.step(n)

    def settle(self, bodies: list[int], max_time: float) -> None:
        """Step until ``bodies`` are at rest or ``max_time`` s have passed (:func:`sim.scene.settle`)."""
        settle(self.p, bodies, max_time)

    def base_z(self, body: int) -> float:
        """Height of a body's base (m)."""
        return float(self.p.getBasePositionAndOrientation(body)[0][2])

    def clear_objects(self) -> None:
        for o in self.objects:
            self.p.removeBody(o.body)
        self.objects = []

    def spawn_object(self, index: int, spread_m: float = 0.05, path: str | None = None) -> SimObject:
        """Drop ``random_urdfs/<index>`` (or ``path``) near the view centre, scaled to fit; settle."""
        p = self.p
        path = path or ObjectRef(f"{index:03d}").urdf
        centre = self.table_centre()
        xy = centre[:2] + self.rng.uniform(-spread_m, spread_m, 2)
        orn = pb.getQuaternionFromEuler([0, 0, self.rng.uniform(-math.pi, math.pi)])
        scale = OBJECT_SCALE
        drop = [xy[0], xy[1], self.table_top + DROP_HEIGHT]
        body = p.loadURDF(path, drop, orn, globalScaling=scale)
        lo, hi = p.getAABB(body)
        short = min(hi[0] - lo[0], hi[1] - lo[1])
        if short > OBJECT_MAX_SHORT_SIDE:
            p.removeBody(body)
            scale *= OBJECT_MAX_SHORT_SIDE / short
            body = p.loadURDF(path, drop, orn, globalScaling=scale)
        lo, _ = p.getAABB(body)
        pos, _ = p.getBasePositionAndOrientation(body)
        p.resetBasePositionAndOrientation(body, [pos[0], pos[1], pos[2] - (lo[2] - self.table_top) + 0.002], orn)
        p.changeDynamics(
            body, -1, mass=float(self.rng.uniform(0.05, 0.2)), lateralFriction=float(self.rng.uniform(0.7, 1.0))
        )
        self.step(DROP_SETTLE_STEPS)
        obj = SimObject(body, index, self.base_z(body))
        self.objects.append(obj)
        return obj

    def object_height_gain(self, obj: SimObject) -> float:
        """How far the object's base is above where it rested (m)."""
        return self.base_z(obj.body) - obj.rest_z

    def close(self) -> None:
        self.scene.close()
        self._urdf_dir.cleanup()
