"""A parallel-jaw gripper with the Baxter electric gripper's geometry, and grasp planning from a rectangle.

Geometry (Rethink Baxter electric parallel gripper, ``baxter_description``):
the extended fingers' collision boxes are 0.01 m thick, 0.0135 m wide (the jaw)
and 0.1127 m long; each finger travels 0.0208 m (a 41.7 mm stroke) and the
fingers mount in slots that place that stroke within a 0-10 cm opening.  The
simulation lets the fingers travel the whole 0-10 cm range (as if the slot were
chosen for each object): with the real stroke, the fingers opened to a
rectangle's width + margin could not close on the narrow part of many objects
(measured: mask-heuristic success 100 % -> 80 % on lenient single objects).

The gripper is a floating body moved by a fixed constraint (``changeConstraint``
each step); its two fingers are prismatic joints closed by position motors with
a force limit.  It is parked outside the camera's view while rendering.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import cv2
import numpy as np

from grasp.geometry import to_corners

if TYPE_CHECKING:  # pragma: no cover
    from pybullet_utils.bullet_client import BulletClient

    from sim.camera import Camera

# --- Baxter electric gripper geometry (metres) ---
FINGER_THICKNESS = 0.01  # along the opening direction
FINGER_WIDTH = 0.0135  # jaw size, across the opening direction
FINGER_LENGTH = 0.1127
MAX_OPENING = 0.10  # the widest slot's full opening
PALM_HALF = (0.07, 0.025, 0.02)  # palm box half extents (x along the opening)
PALM_MASS = 0.5
FINGER_MASS = 0.05
FINGER_FRICTION = 1.0
# Torsional friction of the rubber pads (Bullet: torque <= coefficient x normal force, in metres):
# about mu x the effective radius of a 1.35 x 3.7 cm pad.
FINGER_SPINNING_FRICTION = 0.005

# --- actuation ---
OPEN_MARGIN = 0.015  # opening beyond the rectangle's width (metres, total)
GRIP_FORCE = 20.0  # N per finger: keeps penetration < 1 mm at 50 solver iterations
CLOSE_SPEED = 0.1  # m/s per finger
ARM_FORCE = 300.0  # N, the constraint that moves the gripper

# --- planning from the depth image ---
APPROACH_CLEARANCE = 0.02  # start the descent this far above the highest surface seen
TIP_CLEARANCE = 0.004  # fingertips stop this far above the table
GRASP_DEPTH = 0.03  # fingertips go this far below the top surface inside the rectangle
TOP_PERCENTILE = 90  # of the heights inside the rectangle: the top surface, robust to noise
DEFAULT_OBJECT_HEIGHT = 0.03  # used where the rectangle holds no valid depth
PARK_POSITION = (0.9, 0.9, 0.5)  # out of the camera's view


@dataclass(frozen=True)
class Fingers:
    """How far the fingers close (inner gap, m) and how close to the table the fingertips may go (m).

    The default, :data:`SIM_FINGERS`, is this simulation's gripper (fingers that close fully, 4 mm
    clearance).  A cell's calibration says its own (``gripper.min_opening``: the simulated Baxter's narrow
    fingers in the slot it uses close to 16 mm; ``gripper.table_clearance``): :func:`sim.cell.fingers.cell_fingers`
    reads them, and labels made with those are grasps that gripper can make.
    """

    closed_gap: float = 0.0
    tip_clearance: float = TIP_CLEARANCE

    def validate(self) -> None:
        if not 0.0 <= self.closed_gap < MAX_OPENING - OPEN_MARGIN:
            raise ValueError(f"closed_gap must be in [0, {MAX_OPENING - OPEN_MARGIN:.3f}) m, got {self.closed_gap}")
        if not 0.0 <= self.tip_clearance <= GRASP_DEPTH:
            raise ValueError(f"tip_clearance must be in [0, {GRASP_DEPTH}] m, got {self.tip_clearance}")


SIM_FINGERS = Fingers()


@dataclass(frozen=True)
class GraspPose:
    """A grasp in the world: fingertip centre (3,), yaw of the opening direction, opening width (m), and the
    gap the fingers close to (m)."""

    position: tuple[float, float, float]
    yaw: float
    width: float
    approach_z: float
    closed_gap: float = SIM_FINGERS.closed_gap

    @property
    def opening(self) -> float:
        """Finger opening used: width + margin, capped at the widest slot."""
        return float(min(self.width + OPEN_MARGIN, MAX_OPENING))


class Gripper:
    """The gripper body in one pybullet client (created by :class:`sim.scene.World`)."""

    def __init__(self, client: BulletClient) -> None:
        self.p = client
        p = client
        palm_col = p.createCollisionShape(p.GEOM_BOX, halfExtents=PALM_HALF)
        palm_vis = p.createVisualShape(p.GEOM_BOX, halfExtents=PALM_HALF, rgbaColor=[0.2, 0.2, 0.2, 1])
        half = [FINGER_THICKNESS / 2, FINGER_WIDTH / 2, FINGER_LENGTH / 2]
        f_col = p.createCollisionShape(p.GEOM_BOX, halfExtents=half)
        f_vis = p.createVisualShape(p.GEOM_BOX, halfExtents=half, rgbaColor=[0.6, 0.6, 0.6, 1])
        z = -PALM_HALF[2] - FINGER_LENGTH / 2
        start = MAX_OPENING / 2 + FINGER_THICKNESS / 2
        self.body = p.createMultiBody(
            baseMass=PALM_MASS,
            baseCollisionShapeIndex=palm_col,
            baseVisualShapeIndex=palm_vis,
            basePosition=PARK_POSITION,
            linkMasses=[FINGER_MASS, FINGER_MASS],
            linkCollisionShapeIndices=[f_col, f_col],
            linkVisualShapeIndices=[f_vis, f_vis],
            linkPositions=[[0, 0, z], [0, 0, z]],
            linkOrientations=[[0, 0, 0, 1], [0, 0, 0, 1]],
            linkInertialFramePositions=[[0, 0, 0], [0, 0, 0]],
            linkInertialFrameOrientations=[[0, 0, 0, 1], [0, 0, 0, 1]],
            linkParentIndices=[0, 0],
            linkJointTypes=[p.JOINT_PRISMATIC, p.JOINT_PRISMATIC],
            linkJointAxis=[[1, 0, 0], [1, 0, 0]],
        )
        self.fingers = (0, 1)
        for j, q in zip(self.fingers, (-start, start), strict=True):
            p.resetJointState(self.body, j, q)
            p.changeDynamics(
                self.body, j, lateralFriction=FINGER_FRICTION, spinningFriction=FINGER_SPINNING_FRICTION
            )
        self.constraint = p.createConstraint(
            self.body, -1, -1, -1, p.JOINT_FIXED, [0, 0, 0], [0, 0, 0], childFramePosition=PARK_POSITION
        )
        self.hold(PARK_POSITION, 0.0)
        self.set_fingers(MAX_OPENING)

    # The base (palm centre) is this far above the fingertip centre.
    TIP_OFFSET = PALM_HALF[2] + FINGER_LENGTH

    def _orn(self, yaw: float) -> list[float]:
        return list(self.p.getQuaternionFromEuler([0.0, 0.0, yaw]))

    def hold(self, tip: tuple[float, float, float] | np.ndarray, yaw: float) -> None:
        """Command the gripper's fingertip centre to ``tip`` (3,) with the opening direction at ``yaw``."""
        x, y, z = tip
        self.p.changeConstraint(
            self.constraint, [x, y, z + self.TIP_OFFSET], self._orn(yaw), maxForce=ARM_FORCE
        )

    def tip_height(self) -> float:
        """Current height of the fingertip centre (m)."""
        return float(self.p.getBasePositionAndOrientation(self.body)[0][2] - self.TIP_OFFSET)

    def teleport(self, tip: tuple[float, float, float] | np.ndarray, yaw: float, opening: float) -> None:
        """Place the gripper (fingertip centre, yaw) with the fingers open to ``opening``, at rest."""
        x, y, z = tip
        self.p.resetBasePositionAndOrientation(self.body, [x, y, z + self.TIP_OFFSET], self._orn(yaw))
        self.p.resetBaseVelocity(self.body, [0, 0, 0], [0, 0, 0])
        q = opening / 2 + FINGER_THICKNESS / 2
        for j, s in zip(self.fingers, (-1.0, 1.0), strict=True):
            self.p.resetJointState(self.body, j, s * q, 0.0)
        self.hold(tip, yaw)
        self.set_fingers(opening)

    def park(self) -> None:
        """Move the gripper out of the camera's view."""
        self.teleport(PARK_POSITION, 0.0, MAX_OPENING)

    def set_fingers(self, opening: float, force: float = GRIP_FORCE) -> None:
        """Drive the fingers towards an inner gap of ``opening`` metres with at most ``force`` N each."""
        q = max(opening, 0.0) / 2 + FINGER_THICKNESS / 2
        for j, s in zip(self.fingers, (-1.0, 1.0), strict=True):
            self.p.setJointMotorControl2(
                self.body,
                j,
                self.p.POSITION_CONTROL,
                targetPosition=s * q,
                force=force,
                maxVelocity=CLOSE_SPEED,
            )

    def gap(self) -> float:
        """Current inner gap between the fingers (m)."""
        ql = self.p.getJointState(self.body, self.fingers[0])[0]
        qr = self.p.getJointState(self.body, self.fingers[1])[0]
        return float(qr - ql - FINGER_THICKNESS)

    def touching(self, body: int) -> tuple[bool, bool]:
        """Whether ``body`` touches the (left, right) finger."""
        return tuple(  # type: ignore[return-value]
            bool(self.p.getContactPoints(bodyA=self.body, bodyB=body, linkIndexA=j)) for j in self.fingers
        )

    def contact_force(self, exclude: int | None = None) -> float:
        """Total normal force (N) on the gripper from bodies other than ``exclude``."""
        total = 0.0
        for c in self.p.getContactPoints(bodyA=self.body):
            if c[2] != exclude:
                total += c[9]
        return total


def plan_grasp(
    rect: np.ndarray,
    camera: Camera,
    depth: np.ndarray,
    table_z: float,
    heights: np.ndarray | None = None,
    fingers: Fingers = SIM_FINGERS,
) -> GraspPose:
    """A rectangle (5,) in image pixels and the sensor depth (H, W) -> a world grasp.

    The fingertip height comes from the surface *inside the whole rectangle*
    (its :data:`TOP_PERCENTILE` height), not the centre pixel, so concave
    objects (an upright mug, whose centre pixel sees the inside) are grasped
    by their walls; holes (depth 0) are ignored.  ``heights`` (H, W), the world
    height of every pixel (NaN at holes), may be passed to save recomputing it.  ``fingers`` sets the
    fingertips' lowest height and the gap they close to.
    """
    rect = np.asarray(rect, dtype=np.float64).reshape(5)
    if heights is None:
        heights = camera.point_cloud(depth)[..., 2]
    valid_all = np.isfinite(heights)
    scene_top = float(np.max(heights[valid_all])) if valid_all.any() else table_z + DEFAULT_OBJECT_HEIGHT
    finger_px = FINGER_WIDTH / camera.metres_per_pixel(table_z)
    inside = _rect_mask(rect, depth.shape, finger_px)
    h_in = heights[inside & valid_all]
    top = float(np.percentile(h_in, TOP_PERCENTILE)) if h_in.size else table_z + DEFAULT_OBJECT_HEIGHT
    top = max(top, table_z)
    tip_z = max(table_z + fingers.tip_clearance, top - GRASP_DEPTH)
    cx, cy, w, _, theta = rect
    u = np.array([np.cos(theta), -np.sin(theta)])
    ends = np.array([[cx, cy] - u * w / 2, [cx, cy] + u * w / 2])
    plane = (top + tip_z) / 2
    a, b = camera.pixel_to_plane(ends, plane)
    centre = camera.pixel_to_plane(np.array([cx, cy]), plane)
    d = b - a
    return GraspPose(
        position=(float(centre[0]), float(centre[1]), float(tip_z)),
        yaw=float(np.arctan2(d[1], d[0])),
        width=float(np.hypot(d[0], d[1])),
        approach_z=float(max(scene_top, top) + APPROACH_CLEARANCE),
        closed_gap=fingers.closed_gap,
    )


def _rect_mask(rect: np.ndarray, shape: tuple[int, int], min_jaw_px: float) -> np.ndarray:
    """Pixels (H, W) bool inside the rectangle (5,), its jaw size at least ``min_jaw_px``."""
    r = rect.copy()
    r[3] = max(r[3], min_jaw_px)
    mask = np.zeros(shape, dtype=np.uint8)
    # corners in the edge convention -> cv2's centre convention
    cv2.fillConvexPoly(mask, np.round((to_corners(r)[0] - 0.5) * 16).astype(np.int32), 1, shift=4)
    return mask.astype(bool)
