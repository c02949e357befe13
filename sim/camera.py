"""Pinhole camera of the simulation: intrinsics, pose, pybullet matrices, pixel <-> world (numpy only).

Conventions:

* Pixels: ``(u, v)`` with u right and v down, *edge* convention — pixel index
  ``i`` covers ``[i, i + 1)`` and its centre is ``i + 0.5`` (the convention
  under which ``grasp.framing`` scales coordinates by a plain factor).  The
  principal point of a ``W x H`` image is therefore ``(W / 2, H / 2)``.
* Camera frame (OpenCV): x right, y down, z forward (the optical axis);
  ``depth`` is the z coordinate of a point in that frame, in metres — what
  the linearised z-buffer gives.
* World: z up, the table top at ``z = table_z``.  The untilted top-down camera
  looks along world -z with image right = world +x and image up = world +y, so
  an angle counter-clockwise *as seen* in the image is counter-clockwise about
  world +z.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from grasp.framing import CORNELL_METRES_PER_PIXEL, DEFAULT_SCALE, scale_for

# Cornell's frames are ~1.16 mm per camera pixel at the table; the networks see them
# at grasp.framing.DEFAULT_SCALE (0.7 net px per camera px), i.e. ~1.66 mm per
# network pixel.  The simulated camera renders at that network density at its
# nominal height, so frames go to the network with scale 1 (see frame_scale).
NOMINAL_METRES_PER_PIXEL = CORNELL_METRES_PER_PIXEL / DEFAULT_SCALE
RENDER_HALF_PIXEL = 0.5


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics in pixels (edge convention) and clipping planes in metres."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    near: float
    far: float

    @classmethod
    def from_fov(cls, width: int, height: int, fov_y_deg: float, near: float, far: float) -> Intrinsics:
        """Square pixels, principal point at the image centre, vertical field of view in degrees."""
        fy = (height / 2) / np.tan(np.deg2rad(fov_y_deg) / 2)
        return cls(width, height, float(fy), float(fy), width / 2, height / 2, near, far)

    @property
    def fov_y_deg(self) -> float:
        return float(np.rad2deg(2 * np.arctan((self.height / 2) / self.fy)))

    @property
    def matrix(self) -> np.ndarray:
        """The 3x3 camera matrix K."""
        return np.array([[self.fx, 0, self.cx], [0, self.fy, self.cy], [0, 0, 1.0]])

    def projection_matrix(self, half_pixel: bool = True) -> list[float]:
        """OpenGL projection matrix (column-major 16 floats) for pybullet's TinyRenderer.

        TinyRenderer samples pixel column ``i`` at screen x = ``i`` and row ``j``
        at screen y (up) = ``H - 1 - j`` (measured: a sphere's silhouette is off
        by (+0.5, -0.5) px with the plain matrix), so the principal point is moved
        by half a pixel to make pixel ``i`` show the ray through ``i + 0.5``.
        ``half_pixel=False`` gives the plain matrix (pixel ``i`` shows the ray
        through ``i``: the robot cell's camera, rendered as its calibration was measured).
        """
        w, h, n, f = self.width, self.height, self.near, self.far
        shift = RENDER_HALF_PIXEL if half_pixel else 0.0
        cx, cy = self.cx - shift, self.cy + shift
        m = np.zeros((4, 4))
        m[0, 0] = 2 * self.fx / w
        m[1, 1] = 2 * self.fy / h
        m[0, 2] = 1 - 2 * cx / w
        m[1, 2] = 2 * cy / h - 1
        m[2, 2] = -(f + n) / (f - n)
        m[2, 3] = -2 * f * n / (f - n)
        m[3, 2] = -1.0
        return m.T.reshape(-1).tolist()

    def linearise_depth(self, zbuffer: np.ndarray) -> np.ndarray:
        """pybullet's z-buffer (H, W) in [0, 1] -> depth along the optical axis in metres (H, W)."""
        zb = np.asarray(zbuffer, dtype=np.float64)
        n, f = self.near, self.far
        return (f * n / (f - (f - n) * zb)).astype(np.float32)


def look_at_rotation(forward: np.ndarray, right_hint: np.ndarray | None = None) -> np.ndarray:
    """Rotation (3, 3) whose columns are the camera x (right), y (down), z (forward) axes in world.

    ``right_hint`` (3,), default world +x, is the direction image-right is closest to.
    """
    right_hint = np.array([1.0, 0.0, 0.0]) if right_hint is None else np.asarray(right_hint, dtype=np.float64)
    z = np.asarray(forward, dtype=np.float64)
    z = z / np.linalg.norm(z)
    x = right_hint - np.dot(right_hint, z) * z
    x = x / np.linalg.norm(x)
    y = np.cross(z, x)
    return np.column_stack([x, y, z])


@dataclass(frozen=True)
class Camera:
    """A camera: intrinsics and pose (``rotation`` camera->world (3, 3), ``position`` (3,))."""

    intrinsics: Intrinsics
    rotation: np.ndarray
    position: np.ndarray

    @classmethod
    def top_down(
        cls,
        intrinsics: Intrinsics,
        target: np.ndarray,
        distance: float,
        tilt: tuple[float, float] = (0.0, 0.0),
    ) -> Camera:
        """Camera ``distance`` m from ``target`` (3,), looking at it, tilted by (about x, about y) rad."""
        ax, ay = tilt
        rx = np.array([[1, 0, 0], [0, np.cos(ax), -np.sin(ax)], [0, np.sin(ax), np.cos(ax)]])
        ry = np.array([[np.cos(ay), 0, np.sin(ay)], [0, 1, 0], [-np.sin(ay), 0, np.cos(ay)]])
        up = ry @ rx @ np.array([0.0, 0.0, 1.0])
        target = np.asarray(target, dtype=np.float64)
        return cls(intrinsics, look_at_rotation(-up), target + distance * up)

    def view_matrix(self) -> list[float]:
        """OpenGL view matrix (column-major 16 floats) for pybullet."""
        r_gl = self.rotation * np.array([1.0, -1.0, -1.0])  # GL camera: y up, z backward
        m = np.eye(4)
        m[:3, :3] = r_gl.T
        m[:3, 3] = -r_gl.T @ self.position
        return m.T.reshape(-1).tolist()

    def world_to_camera(self, points: np.ndarray) -> np.ndarray:
        """World points (..., 3) -> camera-frame points (..., 3)."""
        return (np.asarray(points, dtype=np.float64) - self.position) @ self.rotation

    def camera_to_world(self, points: np.ndarray) -> np.ndarray:
        """Camera-frame points (..., 3) -> world points (..., 3)."""
        return np.asarray(points, dtype=np.float64) @ self.rotation.T + self.position

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World points (..., 3) -> pixels (..., 2) and depth (...,) in metres."""
        pc = self.world_to_camera(points)
        k = self.intrinsics
        z = pc[..., 2]
        uv = np.stack([k.fx * pc[..., 0] / z + k.cx, k.fy * pc[..., 1] / z + k.cy], axis=-1)
        return uv, z

    def rays(self, uv: np.ndarray) -> np.ndarray:
        """Pixels (..., 2) -> camera-frame ray directions (..., 3) with z = 1."""
        uv = np.asarray(uv, dtype=np.float64)
        k = self.intrinsics
        return np.stack(
            [(uv[..., 0] - k.cx) / k.fx, (uv[..., 1] - k.cy) / k.fy, np.ones(uv.shape[:-1])], axis=-1
        )

    def unproject(self, uv: np.ndarray, depth: np.ndarray) -> np.ndarray:
        """Pixels (..., 2) and depth (...,) along the optical axis -> world points (..., 3)."""
        return self.camera_to_world(self.rays(uv) * np.asarray(depth, dtype=np.float64)[..., None])

    def pixel_to_plane(self, uv: np.ndarray, z: float | np.ndarray) -> np.ndarray:
        """Pixels (..., 2) -> world points (..., 3) where their rays cross the horizontal plane(s) ``z``."""
        d = self.rays(uv) @ self.rotation.T  # world directions of the rays
        t = (np.asarray(z, dtype=np.float64) - self.position[2]) / d[..., 2]
        return self.position + d * t[..., None]

    def pixel_grid(self) -> np.ndarray:
        """Centres of all pixels (H, W, 2) in the edge convention."""
        k = self.intrinsics
        u, v = np.meshgrid(np.arange(k.width) + 0.5, np.arange(k.height) + 0.5)
        return np.stack([u, v], axis=-1)

    def point_cloud(self, depth: np.ndarray) -> np.ndarray:
        """Depth image (H, W) in metres -> world points (H, W, 3) of every pixel (NaN where depth <= 0)."""
        d = np.where(depth > 0, depth, np.nan)
        return self.unproject(self.pixel_grid(), d)

    def metres_per_pixel(self, z: float) -> float:
        """Size of one pixel on the horizontal plane ``z`` seen along the optical axis, in metres."""
        centre = np.array([self.intrinsics.cx, self.intrinsics.cy])
        a = self.pixel_to_plane(centre, z)
        b = self.pixel_to_plane(centre + np.array([1.0, 0.0]), z)
        return float(np.linalg.norm(b - a))


def frame_scale(object_scale: float = DEFAULT_SCALE, metres_per_pixel: float | None = None) -> float:
    """Scale for ``grasp.framing.frame_to_input`` that brings a sim frame to a model's object scale.

    A model's ``object_scale`` is in network pixels per Cornell camera pixel.  ``metres_per_pixel``: the frame's
    at the table as its cell's calibration reports (``Observation.calibration``, a setup family's scene); None:
    the nominal camera, which renders at ``NOMINAL_METRES_PER_PIXEL`` at its nominal height.
    """
    return scale_for(NOMINAL_METRES_PER_PIXEL if metres_per_pixel is None else metres_per_pixel, object_scale)
