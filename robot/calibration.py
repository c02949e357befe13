"""Cell calibration from YAML: camera intrinsics, camera pose, table plane, gripper, workspace, pick.

The camera frame is the *optical* frame (x right, y down, z forward along the
optical axis), as in ``sensor_msgs/CameraInfo``.  The extrinsic is either

* ``mode: fixed`` -- ``transform`` is ``base <- camera`` (a camera fixed in the cell), or
* ``mode: hand_eye`` -- ``transform`` is ``endpoint <- camera`` (a hand camera); it is
  composed with the limb's endpoint pose (``base <- endpoint``) at capture time.

Lengths are metres, angles radians, quaternions ``(x, y, z, w)``.  See
``robot/configs/*.yaml`` for complete examples.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from robot.transforms import make_transform, matrix_from_quat, quat_from_euler, transform_from_pose

__all__ = [
    "CalibrationError",
    "TransformSpec",
    "CameraSpec",
    "ExtrinsicSpec",
    "GripperSpec",
    "WorkspaceSpec",
    "PickSpec",
    "CheckPoint",
    "Calibration",
    "load_calibration",
]

CONFIGS = Path(__file__).with_name("configs")  # the shipped calibrations (package data)
DEFAULT_HOVER_HEIGHT_M = 0.15
DEFAULT_LIFT_HEIGHT_M = 0.15
DEFAULT_MAX_AGE_S = 1.0


class CalibrationError(ValueError):
    """The calibration file is missing or invalid."""


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class TransformSpec(_Strict):
    """A rigid transform: translation plus either a quaternion ``(x, y, z, w)`` or ``rpy``."""

    translation: tuple[float, float, float]
    quaternion: tuple[float, float, float, float] | None = None
    rpy: tuple[float, float, float] | None = None

    @model_validator(mode="after")
    def _one_rotation(self) -> TransformSpec:
        if (self.quaternion is None) == (self.rpy is None):
            raise ValueError("give exactly one of 'quaternion' (x, y, z, w) or 'rpy'")
        if self.quaternion is not None and not np.linalg.norm(self.quaternion) > 0:
            raise ValueError("quaternion must be non-zero")
        return self

    def quat(self) -> np.ndarray:
        """The rotation as a unit quaternion (4,)."""
        q = np.array(self.quaternion) if self.quaternion is not None else quat_from_euler(*self.rpy)
        return q / np.linalg.norm(q)

    def matrix(self) -> np.ndarray:
        """The transform (4, 4)."""
        return make_transform(matrix_from_quat(self.quat()), np.array(self.translation))


class CameraSpec(_Strict):
    """Pinhole intrinsics in pixels; OpenCV distortion ``k1 k2 p1 p2 [k3 ...]``."""

    name: str = "camera"
    width: int = Field(gt=0)
    height: int = Field(gt=0)
    fx: float = Field(gt=0)
    fy: float = Field(gt=0)
    cx: float
    cy: float
    distortion: tuple[float, ...] = ()
    depth_scale: float = Field(default=0.001, gt=0, description="depth image units -> metres")
    topic: str | None = None

    def matrix(self) -> np.ndarray:
        """Camera matrix K (3, 3)."""
        return np.array([[self.fx, 0, self.cx], [0, self.fy, self.cy], [0, 0, 1.0]])


class ExtrinsicSpec(_Strict):
    mode: Literal["fixed", "hand_eye"]
    transform: TransformSpec


class GripperSpec(_Strict):
    """Opening range between the fingertips, in metres, and how to approach."""

    min_opening: float = Field(ge=0)
    max_opening: float = Field(gt=0)
    margin: float = Field(default=0.01, ge=0, description="open this much wider than the grasp first")
    finger_depth: float = Field(default=0.02, ge=0, description="fingertips below the grasped surface")
    table_clearance: float = Field(default=0.005, ge=0, description="fingertips never closer to the table")
    finger_thickness: float = Field(default=0.01, gt=0, description="each finger, along the closing direction")

    @model_validator(mode="after")
    def _ordered(self) -> GripperSpec:
        if self.max_opening <= self.min_opening:
            raise ValueError("gripper max_opening must exceed min_opening")
        return self

    def open_width(self, opening_m: float) -> float:
        """The gap (m) the fingers open to before descending on a grasp ``opening_m`` wide: margin added, in range."""
        return float(np.clip(opening_m + self.margin, self.min_opening, self.max_opening))

    def percent(self, opening_m: float) -> float:
        """Opening (m) -> Baxter gripper position (0 closed ... 100 open), clipped."""
        frac = (opening_m - self.min_opening) / (self.max_opening - self.min_opening)
        return float(np.clip(frac, 0.0, 1.0) * 100.0)


class WorkspaceSpec(_Strict):
    """Axis-aligned box in ``base`` that every commanded gripper position must lie in."""

    min: tuple[float, float, float]
    max: tuple[float, float, float]

    @model_validator(mode="after")
    def _ordered(self) -> WorkspaceSpec:
        if not all(lo < hi for lo, hi in zip(self.min, self.max, strict=True)):
            raise ValueError("workspace min must be below max on every axis")
        return self

    def contains(self, p: np.ndarray) -> bool:
        """Whether a point (3,) lies inside the box."""
        return bool(np.all(np.asarray(p) >= self.min) and np.all(np.asarray(p) <= self.max))


class PickSpec(_Strict):
    limb: Literal["left", "right"] = "left"
    hover_height: float = Field(default=DEFAULT_HOVER_HEIGHT_M, gt=0)
    lift_height: float = Field(default=DEFAULT_LIFT_HEIGHT_M, gt=0)
    handover: TransformSpec | None = None
    max_age_s: float = Field(default=DEFAULT_MAX_AGE_S, gt=0)
    # picks made on fresh frames while the gripper holds nothing after the lift (robot.pipeline.pick_until_held)
    attempts: int = Field(default=1, ge=1)
    # joint speed ratio (the SDK's, default 0.3) from the close to the release: lift and carry slowly (None: as is)
    carry_speed_ratio: float | None = Field(default=None, gt=0, le=1)
    # when every grasp is refused, refit the ones too thin across or too wide to the object (robot.pipeline)
    refit: bool = False


class CheckPoint(_Strict):
    """A surveyed point: its position in ``base`` and where it appears in the image."""

    name: str = ""
    base: tuple[float, float, float]
    pixel: tuple[float, float] | None = None


class Calibration(_Strict):
    """The whole cell description (one YAML file)."""

    camera: CameraSpec
    extrinsic: ExtrinsicSpec
    table_height: float = Field(description="z of the table surface in base (m)")
    gripper: GripperSpec
    workspace: WorkspaceSpec
    pick: PickSpec = PickSpec()
    check_points: tuple[CheckPoint, ...] = ()

    @property
    def hand_eye(self) -> bool:
        return self.extrinsic.mode == "hand_eye"

    def base_from_camera(self, endpoint_pose: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
        """``base <- camera`` (4, 4); a hand-eye calibration needs the endpoint pose ``(position, quat)``."""
        t = self.extrinsic.transform.matrix()
        if not self.hand_eye:
            return t
        if endpoint_pose is None:
            raise CalibrationError("a hand-eye calibration needs the endpoint pose at capture time")
        return transform_from_pose(*endpoint_pose) @ t

    def table_metres_per_pixel(self, endpoint_pose: tuple[np.ndarray, np.ndarray] | None = None) -> float:
        """What one pixel at the image centre covers on the table (m): the optical axis' length to the
        table plane over ``fx``."""
        t = self.base_from_camera(endpoint_pose)
        axis, origin = t[:3, 2], t[:3, 3]
        if axis[2] >= 0 or origin[2] <= self.table_height:
            raise CalibrationError("the camera does not look down at the table: no pixel size on it")
        return float((self.table_height - origin[2]) / axis[2] / self.camera.fx)


def load_calibration(path: str | Path) -> Calibration:
    """Read and validate a calibration YAML; raises :class:`CalibrationError` with the reason."""
    p = Path(path)
    try:
        data = yaml.safe_load(p.read_text())
    except OSError as e:
        raise CalibrationError(f"cannot read calibration {p}: {e.strerror or e}") from e
    except yaml.YAMLError as e:
        raise CalibrationError(f"calibration {p} is not valid YAML: {e}") from e
    if not isinstance(data, dict):
        raise CalibrationError(f"calibration {p} must be a mapping")
    try:
        return Calibration.model_validate(data)
    except ValidationError as e:
        raise CalibrationError(f"invalid calibration {p}: {e}") from e
