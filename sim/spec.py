"""Scene specifications: everything needed to rebuild a scene exactly, with an exact JSON round trip.

A :class:`SceneSpec` holds the objects (catalogue key, scale, resting pose,
colour, mass, friction), the table's colour and texture, the light, the camera
(height, tilt) and the sensor noise, plus the seed it was drawn from.  Floats
are written by ``repr``, so a saved spec reloads bit-identically.

A :class:`ToolSceneSpec` is a scene spec that also holds procedural tools: a
tool's ``ObjectSpec.key`` is ``"tool:<k>"`` and ``spec.tools[key]`` its
:class:`sim.tools.ToolShape` (its ``scale`` multiplies the shape's sizes).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from sim.camera import NOMINAL_METRES_PER_PIXEL, Camera, Intrinsics
from sim.objects import ObjectRef
from sim.textures import TextureSpec
from sim.tools import ToolShape

SCENE_VERSION = 1
TABLE_Z = 0.0
IMAGE_SIZE = 224
NOMINAL_DISTANCE = 0.65  # camera height above the table (m)
TOOL_KEY_PREFIX = "tool:"


def fov_for(image_size: int) -> float:
    """Vertical field of view (degrees) giving the nominal metres per pixel at the nominal distance."""
    return float(np.rad2deg(2 * np.arctan(image_size / 2 * NOMINAL_METRES_PER_PIXEL / NOMINAL_DISTANCE)))


@dataclass
class ObjectSpec:
    """One object: ``index`` is stable within the scene (mask value index + 1)."""

    index: int
    key: str
    scale: float
    position: tuple[float, float, float]
    orientation: tuple[float, float, float, float]
    color: tuple[float, float, float, float]
    mass: float
    friction: float

    @property
    def ref(self) -> ObjectRef:
        return ObjectRef(self.key)


@dataclass
class TableSpec:
    color: tuple[float, float, float]
    texture: TextureSpec | None = None


@dataclass
class LightSpec:
    direction: tuple[float, float, float]
    color: tuple[float, float, float] = (1.0, 1.0, 1.0)
    ambient: float = 0.6
    diffuse: float = 0.35
    specular: float = 0.05
    shadow: bool = False


@dataclass
class CameraSpec:
    width: int = IMAGE_SIZE
    height: int = IMAGE_SIZE
    fov_deg: float = field(default_factory=lambda: fov_for(IMAGE_SIZE))
    distance: float = NOMINAL_DISTANCE
    tilt: tuple[float, float] = (0.0, 0.0)
    target: tuple[float, float, float] = (0.0, 0.0, TABLE_Z)
    near: float = 0.05
    far: float = 2.0
    # metres per pixel at the table that the cell's calibration reports (sim.setups); None: the nominal
    # camera, whose frames go to the networks at the nominal scale (sim.camera.frame_scale)
    calibration: float | None = None

    def camera(self) -> Camera:
        k = Intrinsics.from_fov(self.width, self.height, self.fov_deg, self.near, self.far)
        return Camera.top_down(k, np.array(self.target), self.distance, self.tilt)


@dataclass
class NoiseSpec:
    rgb_sigma: float = 0.0
    depth_sigma: float = 0.0
    holes: float = 0.0
    edge_dropout: float = 0.0
    seed: int = 0


@dataclass
class SceneSpec:
    """Everything that defines a scene; JSON round-trips exactly (floats are written by repr)."""

    seed: int
    objects: list[ObjectSpec]
    table: TableSpec
    light: LightSpec
    camera: CameraSpec = field(default_factory=CameraSpec)
    noise: NoiseSpec = field(default_factory=NoiseSpec)
    physics: str = "lenient"
    version: int = SCENE_VERSION

    def to_dict(self) -> dict:
        """As :func:`dataclasses.asdict`, less a nominal camera's ``calibration`` (None): such scenes save as they
        did before setup families existed."""
        d = asdict(self)
        if d["camera"]["calibration"] is None:
            del d["camera"]["calibration"]
        return d

    @classmethod
    def from_dict(cls, d: dict) -> SceneSpec:
        if d.get("version") != SCENE_VERSION:
            raise ValueError(f"scene version {d.get('version')!r} is not {SCENE_VERSION}")
        t = d["table"]
        return cls(
            seed=int(d["seed"]),
            objects=[
                ObjectSpec(
                    o["index"],
                    o["key"],
                    o["scale"],
                    tuple(o["position"]),
                    tuple(o["orientation"]),
                    tuple(o["color"]),
                    o["mass"],
                    o["friction"],
                )
                for o in d["objects"]
            ],
            table=TableSpec(tuple(t["color"]), TextureSpec.from_dict(t["texture"]) if t["texture"] else None),
            light=LightSpec(**{k: tuple(v) if isinstance(v, list) else v for k, v in d["light"].items()}),
            camera=CameraSpec(**{k: tuple(v) if isinstance(v, list) else v for k, v in d["camera"].items()}),
            noise=NoiseSpec(**d["noise"]),
            physics=d["physics"],
        )

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=1)

    @classmethod
    def from_json(cls, text: str) -> SceneSpec:
        return cls.from_dict(json.loads(text))

    def save(self, path: str | Path) -> None:
        Path(path).write_text(self.to_json())

    @classmethod
    def load(cls, path: str | Path) -> SceneSpec:
        return cls.from_json(Path(path).read_text())

    def without(self, indices: list[int] | set[int]) -> SceneSpec:
        """The scene with the given object indices removed (e.g. picked)."""
        drop = set(indices)
        return replace(self, objects=[o for o in self.objects if o.index not in drop])

    @property
    def object_indices(self) -> list[int]:
        return [o.index for o in self.objects]


@dataclass
class ToolSceneSpec(SceneSpec):
    """A scene spec with tools: ``tools`` maps ``"tool:<k>"`` object keys to their shapes."""

    tools: dict[str, ToolShape] = field(default_factory=dict)

    @classmethod
    def from_dict(cls, d: dict) -> ToolSceneSpec:
        base = SceneSpec.from_dict(d)
        tools = {k: ToolShape.from_dict(v) for k, v in d.get("tools", {}).items()}
        return cls(**{f: getattr(base, f) for f in base.__dataclass_fields__}, tools=tools)

    @classmethod
    def from_json(cls, text: str) -> ToolSceneSpec:
        return cls.from_dict(json.loads(text))

    @classmethod
    def load(cls, path: str | Path) -> ToolSceneSpec:
        return cls.from_json(Path(path).read_text())

    def class_of(self, index: int) -> str | None:
        """The tool class of scene object ``index``, ``None`` for a distractor."""
        o = next(o for o in self.objects if o.index == index)
        return self.tools[o.key].cls if is_tool(o) else None


def is_tool(o: ObjectSpec) -> bool:
    """Whether a scene object is a procedural tool (its shape is in ``ToolSceneSpec.tools``)."""
    return o.key.startswith(TOOL_KEY_PREFIX)
