"""Scenes: objects dropped on a table, settled, rendered top-down with domain randomisation.

A :class:`sim.spec.SceneSpec` (re-exported here) holds everything needed to
rebuild a scene exactly and saves to JSON; :meth:`World.build` rebuilds the
world from it (``resetSimulation`` then every body in the same order), which
gives identical images and identical grasp outcomes; pybullet's
``restoreState`` alone is not bit-reproducible.

Segmentation is reported as scene object indices (``mask == index + 1``,
0 for table and background), independent of pybullet body ids, so it stays
stable when picked objects leave the scene.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace
from functools import cached_property

import cv2
import numpy as np
import pybullet
import pybullet_data
from pybullet_utils.bullet_client import BulletClient

from sim.camera import Camera
from sim.gripper import SIM_FINGERS, Fingers, GraspPose, Gripper, plan_grasp
from sim.objects import ObjectRef
from sim.physics import GRAVITY, PHYSICS_MODES, SOLVER_ITERATIONS, TIME_STEP
from sim.randomise import DrawOptions, draw_scene
from sim.spec import (
    IMAGE_SIZE,
    TABLE_Z,
    CameraSpec,
    LightSpec,
    NoiseSpec,
    ObjectSpec,
    SceneSpec,
    TableSpec,
)
from sim.textures import texture_file

__all__ = [
    "IMAGE_SIZE",
    "PHYSICS_MODES",
    "TABLE_Z",
    "CameraSpec",
    "LightSpec",
    "NoiseSpec",
    "ObjectSpec",
    "Observation",
    "SceneSpec",
    "TableSpec",
    "World",
    "apply_noise",
    "at_rest",
    "camera_image",
    "load_object",
    "make_scene",
    "settle",
]

TABLE_HALF = (0.35, 0.35, 0.02)
VIEW_MARGIN_PX = 4
MIN_VISIBLE_PIXELS = 30
MAX_SCENE_TRIES = 5

# Settling; a little rolling / spinning friction lets round objects come to rest
ROLLING_FRICTION = 0.0005
SPINNING_FRICTION = 0.001
SETTLE_MAX_TIME = 2.5  # s
SETTLE_CHECK_EVERY = 12  # steps
SETTLE_LINEAR = 0.005  # m/s
SETTLE_ANGULAR = 0.05  # rad/s

# Sensor noise shapes (the per-scene amounts are drawn in sim.randomise)
HOLE_RADIUS_PX = (2, 7)
EDGE_STEP = 0.01  # m: a depth step at least this large is an edge for dropout


def load_object(p: BulletClient, o: ObjectSpec, position: Sequence[float], static: bool = False) -> int:
    """Load one ``random_urdfs`` object of a scene at ``position``: its scale, colour, friction and,
    unless ``static``, its mass (the URDF's inertia scaled to it); returns the body id."""
    uid = p.loadURDF(o.ref.urdf, list(position), list(o.orientation), globalScaling=o.scale,
                     useMaximalCoordinates=True, useFixedBase=static)
    p.changeVisualShape(uid, -1, rgbaColor=list(o.color))
    if static:
        p.changeDynamics(uid, -1, lateralFriction=o.friction)
        return uid
    info = p.getDynamicsInfo(uid, -1)
    inertia = (np.asarray(info[2]) * (o.mass / info[0])).tolist()
    p.changeDynamics(uid, -1, mass=o.mass, lateralFriction=o.friction, localInertiaDiagonal=inertia,
                     rollingFriction=ROLLING_FRICTION, spinningFriction=SPINNING_FRICTION)
    return uid


def at_rest(p: BulletClient, uid: int) -> bool:
    """Whether body ``uid`` moves slower than ``SETTLE_LINEAR`` m/s and ``SETTLE_ANGULAR`` rad/s."""
    lin, ang = p.getBaseVelocity(uid)
    return bool(np.linalg.norm(lin) < SETTLE_LINEAR and np.linalg.norm(ang) < SETTLE_ANGULAR)


def settle(p: BulletClient, uids: Iterable[int], max_time: float = SETTLE_MAX_TIME) -> int:
    """Step ``p`` until every body of ``uids`` is at rest (checked every ``SETTLE_CHECK_EVERY`` steps)
    or ``max_time`` s of simulated time have passed; returns the steps taken."""
    uids = list(uids)
    max_steps = int(max_time / TIME_STEP)
    steps = 0
    while steps < max_steps:
        for _ in range(SETTLE_CHECK_EVERY):
            p.stepSimulation()
        steps += SETTLE_CHECK_EVERY
        if all(at_rest(p, uid) for uid in uids):
            break
    return steps


def camera_image(
    p: BulletClient, camera: Camera, light: LightSpec | None = None, half_pixel: bool = True
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Render ``camera``'s view with TinyRenderer: RGB (H, W, 3) uint8, the raw z-buffer (H, W) float64
    (``camera.intrinsics.linearise_depth`` turns it into metres) and pybullet's body ids (H, W) int64.

    ``light``: the scene's light (default: pybullet's); ``half_pixel``: see ``Intrinsics.projection_matrix``.
    """
    k = camera.intrinsics
    lighting = {} if light is None else {
        "lightDirection": list(light.direction),
        "lightColor": list(light.color),
        "lightAmbientCoeff": light.ambient,
        "lightDiffuseCoeff": light.diffuse,
        "lightSpecularCoeff": light.specular,
        "shadow": int(light.shadow),
    }
    _, _, rgba, zbuf, seg = p.getCameraImage(
        k.width,
        k.height,
        camera.view_matrix(),
        k.projection_matrix(half_pixel),
        renderer=pybullet.ER_TINY_RENDERER,
        **lighting,
    )
    rgb = np.asarray(rgba, dtype=np.uint8).reshape(k.height, k.width, 4)[..., :3].copy()
    zb = np.asarray(zbuf, dtype=np.float64).reshape(k.height, k.width)
    return rgb, zb, np.asarray(seg, dtype=np.int64).reshape(k.height, k.width)


@dataclass
class Observation:
    """One rendered view.

    Attributes:
        rgb (ndarray[H, W, 3] uint8): colour image with sensor noise.
        depth (ndarray[H, W] float32): depth in metres along the optical axis, noise and holes (0).
        depth_true (ndarray[H, W] float32): noise-free depth.
        mask (ndarray[H, W] int32): scene object index + 1, 0 for table/background.
        camera: the camera that took it.
        calibration: metres per pixel at the table that the cell's calibration reports (``CameraSpec``'s);
            None for the nominal camera.
    """

    rgb: np.ndarray
    depth: np.ndarray
    depth_true: np.ndarray
    mask: np.ndarray
    camera: Camera
    calibration: float | None = None

    @cached_property
    def heights(self) -> np.ndarray:
        """World height (H, W) of every pixel of the sensor depth, NaN at holes."""
        return self.camera.point_cloud(self.depth)[..., 2]

    def plan(self, rect: np.ndarray, fingers: Fingers = SIM_FINGERS) -> GraspPose:
        """The world grasp for a rectangle (5,) in this view's pixels (see :func:`sim.gripper.plan_grasp`)."""
        return plan_grasp(rect, self.camera, self.depth, TABLE_Z, self.heights, fingers)

    def object_mask(self, index: int) -> np.ndarray:
        """Visible pixels (H, W) bool of scene object ``index``."""
        return self.mask == index + 1

    def visible_objects(self, min_pixels: int = 1) -> list[int]:
        """Scene object indices with at least ``min_pixels`` visible pixels, most visible first."""
        counts = np.bincount(self.mask.reshape(-1), minlength=1)[1:]
        order = np.argsort(-counts, kind="stable")
        return [int(i) for i in order if counts[i] >= min_pixels]


class World:
    """One pybullet DIRECT client that (re)builds scenes, renders them and runs grasp trials."""

    def __init__(self) -> None:
        self.p = BulletClient(connection_mode=pybullet.DIRECT)
        self.p.setAdditionalSearchPath(pybullet_data.getDataPath())
        self.spec: SceneSpec | None = None
        self.object_uids: dict[int, int] = {}
        self.table_uid = -1
        self.gripper: Gripper | None = None

    def close(self) -> None:
        if self.p is not None:
            self.p.disconnect()
            self.p = None  # type: ignore[assignment]

    def __enter__(self) -> World:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # --- building ---
    def build(
        self, spec: SceneSpec, textures: bool = True, fixed: set[int] | frozenset[int] = frozenset()
    ) -> None:
        """Reset the simulation and create table, objects (at their poses, at rest) and the parked gripper.

        ``textures=False`` skips loading the table texture (physics-only builds;
        it changes no physics).  Objects whose index is in ``fixed`` are static.
        """
        p = self.p
        p.resetSimulation()
        p.setPhysicsEngineParameter(
            fixedTimeStep=TIME_STEP, numSolverIterations=SOLVER_ITERATIONS, deterministicOverlappingPairs=1
        )
        p.setGravity(0, 0, GRAVITY)
        col = p.createCollisionShape(p.GEOM_BOX, halfExtents=TABLE_HALF)
        vis = p.createVisualShape(p.GEOM_BOX, halfExtents=TABLE_HALF, rgbaColor=[*spec.table.color, 1.0])
        self.table_uid = p.createMultiBody(0, col, vis, basePosition=[0, 0, TABLE_Z - TABLE_HALF[2]])
        p.changeDynamics(self.table_uid, -1, lateralFriction=1.0)
        if textures and spec.table.texture is not None:
            tex = p.loadTexture(str(texture_file(spec.table.texture)))
            p.changeVisualShape(self.table_uid, -1, textureUniqueId=tex, rgbaColor=[1, 1, 1, 1])
        self.object_uids = {}
        for o in spec.objects:
            static = o.index in fixed
            uid = load_object(p, o, o.position, static)
            self.object_uids[o.index] = uid
        self.gripper = Gripper(p)
        self.spec = spec

    def step(self, n: int = 1) -> None:
        for _ in range(n):
            self.p.stepSimulation()

    def settle(self, max_time: float = SETTLE_MAX_TIME) -> int:
        """Step until every object is at rest (or ``max_time``); returns the steps taken."""
        return settle(self.p, self.object_uids.values(), max_time)

    def poses(self) -> dict[int, tuple[tuple[float, ...], tuple[float, ...]]]:
        """Current (position, orientation) of every scene object index."""
        return {
            i: tuple(tuple(float(v) for v in x) for x in self.p.getBasePositionAndOrientation(uid))
            for i, uid in self.object_uids.items()
        }

    def current_spec(self) -> SceneSpec:
        """The scene spec with every object at its current pose (call after :meth:`settle`)."""
        assert self.spec is not None
        poses = self.poses()
        objs = [
            replace(o, position=poses[o.index][0], orientation=poses[o.index][1])
            for o in self.spec.objects
            if o.index in poses
        ]
        return replace(self.spec, objects=objs)

    def objects_in_view(
        self, margin_px: int = VIEW_MARGIN_PX, min_pixels: int = MIN_VISIBLE_PIXELS
    ) -> list[int]:
        """Indices of objects resting on the table, visible, and not cut by the image border.

        Uses a noise-free render's segmentation (bounding boxes are too loose for rotated meshes).
        """
        assert self.spec is not None
        mask = self.render(noise=False).mask
        border = np.ones(mask.shape, dtype=bool)
        border[margin_px:-margin_px, margin_px:-margin_px] = False
        counts = np.bincount(mask.reshape(-1), minlength=max(self.object_uids, default=0) + 2)
        cut = set(np.unique(mask[border]).tolist())
        keep = []
        for i, uid in self.object_uids.items():
            z = self.p.getBasePositionAndOrientation(uid)[0][2]
            if z > TABLE_Z and counts[i + 1] >= min_pixels and (i + 1) not in cut:
                keep.append(i)
        return keep

    # --- rendering ---
    def render(self, noise_key: int = 0, noise: bool = True) -> Observation:
        """Render the current world from the scene's camera; ``noise_key`` varies the sensor noise draw."""
        assert self.spec is not None and self.gripper is not None
        spec = self.spec
        cam = spec.camera.camera()
        rgb, zbuf, seg = camera_image(self.p, cam, spec.light)
        depth_true = cam.intrinsics.linearise_depth(zbuf.astype(np.float32))
        lut = {uid: i + 1 for i, uid in self.object_uids.items()}
        mask = np.zeros(seg.shape, dtype=np.int32)
        for uid, value in lut.items():
            mask[seg == uid] = value
        rgb, depth = (
            apply_noise(rgb, depth_true, spec.noise, noise_key) if noise else (rgb, depth_true.copy())
        )
        return Observation(rgb, depth, depth_true, mask, cam, spec.camera.calibration)


def apply_noise(
    rgb: np.ndarray, depth: np.ndarray, noise: NoiseSpec, key: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """Sensor noise: Gaussian RGB and depth noise, depth holes (0) as blobs and at depth edges."""
    rng = np.random.default_rng([noise.seed, key])
    out_rgb = rgb
    if noise.rgb_sigma > 0:
        out_rgb = np.clip(rgb + rng.normal(0, noise.rgb_sigma, rgb.shape), 0, 255).astype(np.uint8)
    d = depth.astype(np.float32).copy()
    if noise.depth_sigma > 0:
        d += rng.normal(0, noise.depth_sigma, d.shape).astype(np.float32)
    holes = np.zeros(d.shape, dtype=np.uint8)
    for _ in range(rng.poisson(noise.holes) if noise.holes > 0 else 0):
        c = (int(rng.integers(0, d.shape[1])), int(rng.integers(0, d.shape[0])))
        axes = (int(rng.integers(*HOLE_RADIUS_PX)), int(rng.integers(*HOLE_RADIUS_PX)))
        cv2.ellipse(holes, c, axes, float(rng.uniform(0, 180)), 0, 360, 1, -1)
    if noise.edge_dropout > 0:
        gy, gx = np.gradient(depth.astype(np.float64))
        edge = np.hypot(gx, gy) > EDGE_STEP
        holes |= (edge & (rng.random(d.shape) < noise.edge_dropout)).astype(np.uint8)
    d[holes.astype(bool)] = 0.0
    return out_rgb, d


class EmptySceneError(RuntimeError):
    """No object of a drawn scene came to rest in view, however often it was drawn again."""


def make_scene(
    world: World,
    seed: int,
    refs: list[ObjectRef],
    n_objects: int,
    physics: str = "randomised",
    randomise: bool = True,
    image_size: int = IMAGE_SIZE,
    options: DrawOptions | None = None,
) -> SceneSpec:
    """Draw a scene from ``seed``, drop and settle it, keep the objects resting in view (at their rest poses).

    The returned spec is rebuilt (:meth:`World.build`) by every later render and trial.  Scenes with
    tools (``options.tool_fraction > 0``) need a world that builds them (:class:`sim.tool_scenes.ToolWorld`).
    """
    rng = np.random.default_rng(seed)
    for _ in range(MAX_SCENE_TRIES):
        spec = draw_scene(rng, refs, n_objects, physics, randomise, image_size, seed, options or DrawOptions())
        world.build(spec, textures=False)
        world.settle()
        keep = set(world.objects_in_view())
        settled = world.current_spec()
        objs = [replace(o, index=j) for j, o in enumerate(x for x in settled.objects if x.index in keep)]
        if objs:
            return replace(settled, objects=objs)
    raise EmptySceneError(f"scene seed {seed}: no object came to rest in view after {MAX_SCENE_TRIES} draws")
