"""Domain randomisation: drawing a scene's objects, physics, appearance, camera and sensor noise.

Ranges (also in docs/SIM.md): random_urdfs scaled x0.55-0.8; object colours
any hue, saturation and value 0.3-1; table colour plus, 80 % of the time, a
procedural texture (noise, stripes, checker, speckle); light from 35-90 degrees
elevation, any azimuth, ambient 0.45-0.7, diffuse 0.25-0.5, specular 0-0.2,
shadows 25 %; camera 0.60-0.70 m above the table, tilted up to 3 degrees about
each horizontal axis, aimed within 1 cm of the table centre; RGB noise sigma
0-4 grey levels, depth noise sigma 0.5-2 mm, ~3 elliptic depth holes and
dropout of up to 50 % of the pixels at depth edges.

:class:`DrawOptions` widens the draw for training data beyond those defaults:
an object scale multiplier range (log-uniform), a camera-height range, and a
fraction of objects drawn as procedural tools (:mod:`sim.tools`).  With the
default options no extra random number is drawn, so a seed gives exactly the
scene it gave before the options existed.  ``DrawOptions.setup`` names a setup
family (:mod:`sim.setups`) whose ranges replace the camera, light colour, object
scale and friction draws, and whose scenes carry their cell's calibration.
"""

from __future__ import annotations

import colorsys
from dataclasses import dataclass, replace

import numpy as np

from sim.defaults import CAMERA_HEIGHT_RANGE
from sim.objects import NAMED_OBJECTS, ObjectRef
from sim.physics import FRICTION_RANGE, LENIENT_FRICTION, LENIENT_MASS, MASS_RANGE, PHYSICS_MODES
from sim.setups import Setup, calibration_factor, draw_tilt, log_uniform, setup_named
from sim.spec import (
    IMAGE_SIZE,
    TABLE_Z,
    TOOL_KEY_PREFIX,
    CameraSpec,
    LightSpec,
    NoiseSpec,
    ObjectSpec,
    SceneSpec,
    TableSpec,
    ToolSceneSpec,
    fov_for,
)
from sim.textures import TEXTURE_KINDS, TextureSpec
from sim.tools import TOOL_CLASSES, ToolShape, draw_tool

MAX_TILT = np.deg2rad(3.0)
TARGET_JITTER = 0.01
SCALE_RANGE = (0.55, 0.8)  # random_urdfs: fits a 10 cm gripper
DROP_RADIUS_SINGLE = 0.04
DROP_RADIUS_CLUTTER = 0.05
DROP_HEIGHT = 0.05
DROP_SPACING = 0.05
RGB_SIGMA_RANGE = (0.0, 4.0)  # grey levels
DEPTH_SIGMA_RANGE = (0.0005, 0.002)  # m
HOLES_MEAN = 3.0
EDGE_DROPOUT_RANGE = (0.0, 0.5)
SHADOW_PROBABILITY = 0.25
TEXTURE_PROBABILITY = 0.8
TEXTURE_PERIOD_RANGE = (1.5, 12.0)  # texels
FLIP_PROBABILITY = 0.5  # tools dropped upside down
CAMERA_HEIGHT_LIMITS = (0.25, 1.2)  # m: lower cuts most objects; higher shows the table's edge (0.7 m wide)


@dataclass(frozen=True)
class DrawOptions:
    """How far a scene draw goes beyond the default ranges (the defaults change nothing).

    ``object_scale``: (lo, hi) multiplier of every object's scale, drawn
    log-uniformly per object (``(1, 1)``: the catalogue scales alone);
    ``camera_height``: (lo, hi) metres above the table, uniform (randomised
    scenes only; ``--no-randomise`` keeps the nominal 0.65 m);
    ``tool_fraction``: probability that an object is a procedural tool of
    ``tool_classes`` instead of a catalogue object; ``setup``: a
    :data:`sim.setups.SETUPS` family (its ranges replace ``object_scale`` and
    ``camera_height``, which must stay at their defaults).
    """

    object_scale: tuple[float, float] = (1.0, 1.0)
    camera_height: tuple[float, float] = CAMERA_HEIGHT_RANGE
    tool_fraction: float = 0.0
    tool_classes: tuple[str, ...] = TOOL_CLASSES
    setup: str | None = None

    def family(self) -> Setup | None:
        """The setup family, or None for the nominal draw."""
        return None if self.setup is None else setup_named(self.setup)

    def validate(self, randomise: bool = True) -> None:
        """Raise ``ValueError`` naming the first option out of range."""
        lo, hi = self.object_scale
        if not 0 < lo <= hi:
            raise ValueError(f"object scale must be a range 0 < lo <= hi, got {lo}-{hi}")
        lo, hi = self.camera_height
        if not CAMERA_HEIGHT_LIMITS[0] <= lo <= hi <= CAMERA_HEIGHT_LIMITS[1]:
            raise ValueError(
                f"camera height must be a range within {CAMERA_HEIGHT_LIMITS[0]}-{CAMERA_HEIGHT_LIMITS[1]} m "
                f"with lo <= hi, got {lo}-{hi}"
            )
        if not randomise and tuple(self.camera_height) != CAMERA_HEIGHT_RANGE:
            raise ValueError("a camera height range needs randomised scenes (drop --no-randomise)")
        if self.setup is not None:
            self.family().validate()
            if not randomise:
                raise ValueError("a setup family needs randomised scenes (drop --no-randomise)")
            if tuple(self.object_scale) != (1.0, 1.0) or tuple(self.camera_height) != CAMERA_HEIGHT_RANGE:
                raise ValueError(f"setup {self.setup} draws the object scale and camera height itself: "
                                 "leave --object-scale and --camera-height at their defaults")
        if not 0.0 <= self.tool_fraction <= 1.0:
            raise ValueError(f"tool fraction must be within 0-1, got {self.tool_fraction}")
        unknown = sorted(set(self.tool_classes) - set(TOOL_CLASSES))
        if unknown or not self.tool_classes:
            raise ValueError(f"tool classes must be some of {TOOL_CLASSES}, got {list(self.tool_classes)}")


def flat_quaternion(rng: np.random.Generator) -> tuple[float, float, float, float]:
    """A tool's drop orientation: lying flat, any yaw, upside down with :data:`FLIP_PROBABILITY`."""
    yaw = rng.uniform(-np.pi, np.pi)
    flip = np.pi if rng.random() < FLIP_PROBABILITY else 0.0
    # roll by `flip`, then yaw about world z
    cr, sr = np.cos(flip / 2), np.sin(flip / 2)
    cy, sy = np.cos(yaw / 2), np.sin(yaw / 2)
    return (float(sr * cy), float(sr * sy), float(cr * sy), float(cr * cy))


def _random_color(rng: np.random.Generator, sat: tuple[float, float], val: tuple[float, float]) -> tuple:
    r, g, b = colorsys.hsv_to_rgb(rng.uniform(0, 1), rng.uniform(*sat), rng.uniform(*val))
    return float(r), float(g), float(b)


def _random_quaternion(rng: np.random.Generator) -> tuple[float, float, float, float]:
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    return tuple(float(v) for v in q)  # type: ignore[return-value]


def draw_scene(
    rng: np.random.Generator,
    refs: list[ObjectRef],
    n_objects: int,
    physics: str = "randomised",
    randomise: bool = True,
    image_size: int = IMAGE_SIZE,
    seed: int = 0,
    options: DrawOptions = DrawOptions(),
) -> SceneSpec:
    """Draw an unsettled scene: objects above the table, randomised appearance, camera, noise and physics.

    With ``options.tool_fraction > 0`` the result is a :class:`ToolSceneSpec`
    (tools as ``"tool:<k>"`` objects, their shapes in ``tools``).
    """
    if physics not in PHYSICS_MODES:
        raise ValueError(f"physics must be one of {PHYSICS_MODES}, got {physics!r}")
    if n_objects < 1:
        raise ValueError("a scene needs at least one object")
    family = options.family()
    scale_range = options.object_scale if family is None else family.object_scale
    friction_range = FRICTION_RANGE if family is None else family.friction
    picks = rng.choice(len(refs), size=n_objects, replace=n_objects > len(refs))
    radius = DROP_RADIUS_SINGLE if n_objects == 1 else DROP_RADIUS_CLUTTER
    objects = []
    tools: dict[str, ToolShape] = {}
    for i, k in enumerate(picks):
        ref = refs[int(k)]
        shape = None
        if options.tool_fraction > 0 and rng.random() < options.tool_fraction:
            shape = draw_tool(rng, options.tool_classes[int(rng.integers(len(options.tool_classes)))])
            key, scale = f"{TOOL_KEY_PREFIX}{i}", 1.0
            tools[key] = shape
        else:
            key = ref.key
            scale = NAMED_OBJECTS[ref.key][1] if ref.is_named else float(rng.uniform(*SCALE_RANGE))
        scale *= log_uniform(rng, *scale_range)
        xy = rng.uniform(-radius, radius, size=2)
        color = (*_random_color(rng, (0.3, 1.0), (0.3, 1.0)), 1.0) if randomise else (0.8, 0.3, 0.2, 1.0)
        if physics == "randomised":
            mass, friction = float(rng.uniform(*MASS_RANGE)), float(rng.uniform(*friction_range))
        else:
            mass, friction = LENIENT_MASS, LENIENT_FRICTION
        objects.append(
            ObjectSpec(
                i,
                key,
                scale,
                (float(xy[0]), float(xy[1]), DROP_HEIGHT + DROP_SPACING * i),
                _random_quaternion(rng) if shape is None else flat_quaternion(rng),
                color if shape is None else shape.parts[0].color,
                mass,
                friction,
            )
        )
    if randomise:
        texture = None
        if rng.random() < TEXTURE_PROBABILITY:
            kind = TEXTURE_KINDS[int(rng.integers(len(TEXTURE_KINDS)))]
            texture = TextureSpec(
                kind,
                _random_color(rng, (0, 0.6), (0.2, 0.9)),
                _random_color(rng, (0, 0.6), (0.2, 0.9)),
                int(rng.integers(2**31)),
                float(rng.uniform(*TEXTURE_PERIOD_RANGE)),
            )
        table = TableSpec(_random_color(rng, (0, 0.6), (0.2, 0.9)), texture)
        elev = rng.uniform(np.deg2rad(35), np.deg2rad(90))
        azim = rng.uniform(0, 2 * np.pi)
        light = LightSpec(
            (float(np.cos(elev) * np.cos(azim)), float(np.cos(elev) * np.sin(azim)), float(np.sin(elev))),
            _random_color(rng, (0, 0.15 if family is None else family.light_saturation), (0.9, 1.0)),
            float(rng.uniform(0.45, 0.7)),
            float(rng.uniform(0.25, 0.5)),
            float(rng.uniform(0.0, 0.2)),
            bool(rng.random() < SHADOW_PROBABILITY),
        )
        camera = _nominal_camera(rng, image_size, options) if family is None else _setup_camera(rng, family)
        noise = NoiseSpec(
            float(rng.uniform(*RGB_SIGMA_RANGE)),
            float(rng.uniform(*DEPTH_SIGMA_RANGE)),
            HOLES_MEAN,
            float(rng.uniform(*EDGE_DROPOUT_RANGE)),
            int(rng.integers(2**31)),
        )
    else:
        table = TableSpec((0.55, 0.5, 0.45))
        light = LightSpec((0.3, 0.2, 1.0))
        camera = CameraSpec(image_size, image_size, fov_for(image_size))
        noise = NoiseSpec(seed=int(rng.integers(2**31)))
    if options.tool_fraction > 0:
        return ToolSceneSpec(seed, objects, table, light, camera, noise, physics, tools=tools)
    return SceneSpec(seed, objects, table, light, camera, noise, physics)


def _target(rng: np.random.Generator) -> tuple[float, float, float]:
    """Where the camera aims: within :data:`TARGET_JITTER` of the table centre."""
    jitter = rng.uniform(-TARGET_JITTER, TARGET_JITTER, size=2)
    return float(jitter[0]), float(jitter[1]), TABLE_Z


def _nominal_camera(rng: np.random.Generator, image_size: int, options: DrawOptions) -> CameraSpec:
    """The nominal camera: ``options.camera_height``, tilted at most :data:`MAX_TILT` about each axis."""
    distance = float(rng.uniform(*options.camera_height))
    tilt = (float(rng.uniform(-MAX_TILT, MAX_TILT)), float(rng.uniform(-MAX_TILT, MAX_TILT)))
    return CameraSpec(image_size, image_size, fov_for(image_size), distance, tilt, _target(rng))


def _setup_camera(rng: np.random.Generator, family: Setup) -> CameraSpec:
    """A camera of a setup family, with the metres per pixel at the table its cell's calibration reports."""
    size = int(family.image_sizes[int(rng.integers(len(family.image_sizes)))])
    fov, distance = float(rng.uniform(*family.fov_deg)), float(rng.uniform(*family.camera_height))
    camera = CameraSpec(size, size, fov, distance, draw_tilt(rng, family), _target(rng))
    truth = camera.camera().metres_per_pixel(TABLE_Z)
    return replace(camera, calibration=truth * calibration_factor(rng, family))
