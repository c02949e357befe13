"""Procedural hand tools built from pybullet primitives: hammer, screwdriver, wrench, pliers, spanner, file.

Every tool is a :class:`ToolShape`: a class name and a list of :class:`Part`
(boxes and cylinders with a local pose and a colour) in the tool's frame, the
tool lying flat along its local x axis, z up.  :func:`draw_tool` draws one
instance with randomised proportions and colours; :func:`build_tool` creates
it in a pybullet client as one multi-link body (the first part is the base,
the others are rigidly attached by fixed joints), so the segmentation gives
one id per tool.

Sizes are those of small real tools (total length 12-24 cm), kept so that the
graspable part (handle, shaft or bar, 0.5-3 cm across) fits the ~10 cm opening
of the Baxter gripper.  Colours: metal parts grey (value 0.35-0.85, a slight
tint), handles and grips from a palette of plastic colours or wood, with the
hue and value jittered per instance.
"""

from __future__ import annotations

import colorsys
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace

import numpy as np

TOOL_CLASSES = ("hammer", "screwdriver", "wrench", "pliers", "spanner", "file")

BOX, CYLINDER = "box", "cylinder"
ALONG_X = (0.0, np.pi / 2, 0.0)  # roll, pitch, yaw that lays a (z-axis) cylinder along x
ALONG_Y = (np.pi / 2, 0.0, 0.0)

# Colours (HSV): plastic handle hues, wood, metal
PLASTIC_HUES = (0.0, 0.08, 0.15, 0.33, 0.58, 0.66, 0.83)  # red, orange, yellow, green, blue, indigo, magenta
HUE_JITTER = 0.025
PLASTIC_SAT = (0.6, 1.0)
PLASTIC_VAL = (0.55, 0.95)
BLACK_PROBABILITY = 0.12
BLACK_VAL = (0.08, 0.2)
WOOD_HUE = (0.06, 0.1)
WOOD_SAT = (0.45, 0.75)
WOOD_VAL = (0.45, 0.8)
METAL_VAL = (0.35, 0.85)
METAL_TINT = 0.04
DARK_METAL_VAL = (0.2, 0.4)

MIN_PART_MASS = 0.002  # kg; the parts share the tool's mass by volume, at least this each


@dataclass(frozen=True)
class Part:
    """One primitive of a tool.

    ``size``: box half extents (x, y, z), or cylinder (radius, length, 0) with
    its axis along the part's local z; ``position`` (3,) and ``rpy`` (roll,
    pitch, yaw) in the tool frame; ``color`` RGBA in [0, 1].
    """

    shape: str
    size: tuple[float, float, float]
    position: tuple[float, float, float]
    rpy: tuple[float, float, float]
    color: tuple[float, float, float, float]

    @property
    def volume(self) -> float:
        if self.shape == BOX:
            return float(8 * self.size[0] * self.size[1] * self.size[2])
        return float(np.pi * self.size[0] ** 2 * self.size[1])


@dataclass(frozen=True)
class ToolShape:
    """A tool instance: its class name and its parts (the first is the base link)."""

    cls: str
    parts: tuple[Part, ...]

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> ToolShape:
        parts = tuple(
            Part(p["shape"], tuple(p["size"]), tuple(p["position"]), tuple(p["rpy"]), tuple(p["color"]))
            for p in d["parts"]
        )
        return cls(d["cls"], parts)

    def scaled(self, factor: float) -> ToolShape:
        """The same tool ``factor`` times as large (sizes and part positions; ``1.0`` returns ``self``)."""
        if factor == 1.0:
            return self
        parts = tuple(
            replace(
                pt,
                size=tuple(float(v * factor) for v in pt.size),
                position=tuple(float(v * factor) for v in pt.position),
            )
            for pt in self.parts
        )
        return ToolShape(self.cls, parts)

    @property
    def length(self) -> float:
        """Extent (m) along the tool's x axis, from the parts' bounding spheres along x."""
        lo = min(p.position[0] - _half_x(p) for p in self.parts)
        hi = max(p.position[0] + _half_x(p) for p in self.parts)
        return float(hi - lo)


def _half_x(p: Part) -> float:
    if p.shape == BOX:
        c, s = abs(np.cos(p.rpy[2])), abs(np.sin(p.rpy[2]))
        return float(p.size[0] * c + p.size[1] * s)
    return float(p.size[1] / 2 if p.rpy == ALONG_X else p.size[0])


# --- colours ---
def _hsv(h: float, s: float, v: float) -> tuple[float, float, float, float]:
    r, g, b = colorsys.hsv_to_rgb(h % 1.0, s, v)
    return float(r), float(g), float(b), 1.0


def plastic_color(rng: np.random.Generator) -> tuple[float, float, float, float]:
    """A handle / grip colour: a palette hue (jittered), or black."""
    if rng.random() < BLACK_PROBABILITY:
        return _hsv(0.0, 0.0, rng.uniform(*BLACK_VAL))
    hue = PLASTIC_HUES[int(rng.integers(len(PLASTIC_HUES)))] + rng.uniform(-HUE_JITTER, HUE_JITTER)
    return _hsv(hue, rng.uniform(*PLASTIC_SAT), rng.uniform(*PLASTIC_VAL))


def wood_color(rng: np.random.Generator) -> tuple[float, float, float, float]:
    return _hsv(rng.uniform(*WOOD_HUE), rng.uniform(*WOOD_SAT), rng.uniform(*WOOD_VAL))


def metal_color(rng: np.random.Generator, dark: bool = False) -> tuple[float, float, float, float]:
    v = rng.uniform(*(DARK_METAL_VAL if dark else METAL_VAL))
    tint = rng.uniform(-METAL_TINT, METAL_TINT, size=3)
    r, g, b = np.clip(v + tint, 0, 1)
    return float(r), float(g), float(b), 1.0


def handle_color(rng: np.random.Generator, wood_probability: float = 0.4) -> tuple[float, float, float, float]:
    return wood_color(rng) if rng.random() < wood_probability else plastic_color(rng)


# --- the tools (all lengths in metres) ---
def _box(size, position, color, yaw: float = 0.0) -> Part:
    return Part(BOX, tuple(float(v) for v in size), tuple(float(v) for v in position), (0.0, 0.0, float(yaw)), color)


def _cyl(radius: float, length: float, position, color, rpy=ALONG_X) -> Part:
    return Part(CYLINDER, (float(radius), float(length), 0.0), tuple(float(v) for v in position), rpy, color)


def hammer(rng: np.random.Generator) -> ToolShape:
    """Handle (cylinder, 16-22 cm) with a steel head across its end and a striking face."""
    length = rng.uniform(0.16, 0.22)
    r = rng.uniform(0.010, 0.014)
    head_hx, head_hy = rng.uniform(0.011, 0.015), rng.uniform(0.035, 0.048)
    head_hz = rng.uniform(r + 0.002, r + 0.005)
    steel = metal_color(rng)
    x_head = length / 2 - head_hx
    face_r = head_hz * rng.uniform(0.9, 1.0)
    face_len = rng.uniform(0.012, 0.02)
    parts = (
        _cyl(r, length - 2 * head_hx, (-head_hx, 0, 0), handle_color(rng, 0.5)),
        _box((head_hx, head_hy, head_hz), (x_head, 0, 0), steel),
        _cyl(face_r, face_len, (x_head, head_hy + face_len / 2, 0), steel, ALONG_Y),
    )
    return ToolShape("hammer", parts)


def screwdriver(rng: np.random.Generator) -> ToolShape:
    """Thick coloured handle, a thin steel shaft and a flat tip."""
    handle_len, handle_r = rng.uniform(0.06, 0.09), rng.uniform(0.011, 0.015)
    shaft_len, shaft_r = rng.uniform(0.06, 0.11), rng.uniform(0.0025, 0.004)
    steel = metal_color(rng)
    x0 = -(handle_len + shaft_len) / 2
    parts = (
        _cyl(handle_r, handle_len, (x0 + handle_len / 2, 0, 0), plastic_color(rng)),
        _cyl(handle_r * 0.7, 0.008, (x0 + handle_len + 0.004, 0, 0), metal_color(rng, dark=True)),
        _cyl(shaft_r, shaft_len, (x0 + handle_len + shaft_len / 2, 0, 0), steel),
        _box((0.004, shaft_r * 1.6, shaft_r * 0.5), (x0 + handle_len + shaft_len + 0.003, 0, 0), steel),
    )
    return ToolShape("screwdriver", parts)


def wrench(rng: np.random.Generator) -> ToolShape:
    """Adjustable wrench: a flat handle, a wide head with a fixed and a movable jaw around a gap."""
    length = rng.uniform(0.14, 0.20)
    hy, hz = rng.uniform(0.010, 0.013), rng.uniform(0.004, 0.006)
    head_hx, head_hy = rng.uniform(0.018, 0.024), rng.uniform(0.022, 0.028)
    jaw_len, jaw_hy, gap = rng.uniform(0.018, 0.026), rng.uniform(0.006, 0.009), rng.uniform(0.008, 0.016)
    steel = metal_color(rng)
    handle_len = length - 2 * head_hx - jaw_len
    x_head = -length / 2 + handle_len + head_hx
    x_jaw = x_head + head_hx + jaw_len / 2
    grip = plastic_color(rng) if rng.random() < 0.5 else steel
    parts = (
        _box((handle_len / 2, hy, hz), (-length / 2 + handle_len / 2, 0, 0), grip),
        _box((head_hx, head_hy, hz * 1.3), (x_head, 0, 0), steel),
        _box((jaw_len / 2, jaw_hy, hz * 1.3), (x_jaw, gap / 2 + jaw_hy, 0), steel),
        _box((jaw_len / 2 * 0.8, jaw_hy, hz * 1.3), (x_jaw - jaw_len * 0.1, -gap / 2 - jaw_hy, 0), steel),
        _cyl(hz * 1.2, head_hy * 1.2, (x_head - head_hx * 0.5, 0, 0), metal_color(rng, dark=True), ALONG_Y),
    )
    return ToolShape("wrench", parts)


def spanner(rng: np.random.Generator) -> ToolShape:
    """Combination spanner: a thin chrome bar, an open end with two angled prongs, a ring end."""
    length = rng.uniform(0.12, 0.18)
    hy, hz = rng.uniform(0.006, 0.009), rng.uniform(0.003, 0.004)
    ring_r = rng.uniform(0.012, 0.016)
    prong_len, prong_hy, gap = rng.uniform(0.014, 0.02), rng.uniform(0.004, 0.006), rng.uniform(0.008, 0.014)
    tilt = np.deg2rad(rng.uniform(10, 20))
    chrome = metal_color(rng)
    bar_len = length - ring_r - prong_len
    x_bar = -length / 2 + ring_r + bar_len / 2
    x_open = x_bar + bar_len / 2
    c, s = np.cos(tilt), np.sin(tilt)
    parts = [
        _box((bar_len / 2, hy, hz), (x_bar, 0, 0), chrome),
        _cyl(ring_r, 2 * hz, (-length / 2 + ring_r, 0, 0), chrome, (0.0, 0.0, 0.0)),
        _cyl(ring_r * 0.55, 0.001, (-length / 2 + ring_r, 0, hz + 0.0005), metal_color(rng, dark=True), (0, 0, 0)),
        _box((0.006, gap / 2 + 2 * prong_hy, hz), (x_open, 0, 0), chrome),
    ]
    for side in (1.0, -1.0):
        off = np.array([prong_len / 2 * c, prong_len / 2 * s * side])
        y = side * (gap / 2 + prong_hy)
        parts.append(_box((prong_len / 2, prong_hy, hz), (x_open + off[0], y + off[1], 0), chrome, side * tilt))
    return ToolShape("spanner", tuple(parts))


def pliers(rng: np.random.Generator) -> ToolShape:
    """Two diverging handles with plastic grips, a pivot, two converging steel jaws."""
    length = rng.uniform(0.13, 0.19)
    handle_len, jaw_len = 0.6 * length, 0.3 * length
    hy, hz = rng.uniform(0.005, 0.0075), rng.uniform(0.004, 0.006)
    spread = np.deg2rad(rng.uniform(7, 13))
    grip, steel = plastic_color(rng), metal_color(rng)
    pivot_r = rng.uniform(0.009, 0.012)
    x_pivot = length / 2 - jaw_len - pivot_r * 0.5
    parts = [_cyl(pivot_r, 2.2 * hz, (x_pivot, 0, 0), steel, (0.0, 0.0, 0.0))]
    for side in (1.0, -1.0):
        a = np.pi + side * -spread  # handles point towards -x, spreading apart
        cx = x_pivot + np.cos(a) * handle_len / 2
        cy = np.sin(a) * handle_len / 2
        parts.append(_box((handle_len / 2, hy, hz), (cx, cy, 0), grip, a))
        j = side * np.deg2rad(3.0)
        parts.append(
            _box(
                (jaw_len / 2, hy * 0.8, hz),
                (x_pivot + jaw_len / 2 + pivot_r * 0.3, side * hy * 0.8, 0),
                steel,
                -j,
            )
        )
    return ToolShape("pliers", tuple(parts))


def file_tool(rng: np.random.Generator) -> ToolShape:
    """A flat dark steel blade, a tang and a handle."""
    length = rng.uniform(0.16, 0.24)
    blade_len = 0.62 * length
    hy, hz = rng.uniform(0.008, 0.012), rng.uniform(0.002, 0.003)
    handle_len, handle_r = 0.3 * length, rng.uniform(0.010, 0.013)
    dark = metal_color(rng, dark=True)
    x0 = -length / 2
    tang_len = length - blade_len - handle_len
    parts = (
        _box((blade_len / 2, hy, hz), (x0 + handle_len + tang_len + blade_len / 2, 0, 0), dark),
        _box((tang_len / 2, hy * 0.4, hz), (x0 + handle_len + tang_len / 2, 0, 0), dark),
        _cyl(handle_r, handle_len, (x0 + handle_len / 2, 0, 0), handle_color(rng, 0.6)),
    )
    return ToolShape("file", parts)


MAKERS: dict[str, Callable[[np.random.Generator], ToolShape]] = {
    "hammer": hammer,
    "screwdriver": screwdriver,
    "wrench": wrench,
    "pliers": pliers,
    "spanner": spanner,
    "file": file_tool,
}


def draw_tool(rng: np.random.Generator, cls: str) -> ToolShape:
    """One randomised instance of tool class ``cls`` (see :data:`TOOL_CLASSES`)."""
    if cls not in MAKERS:
        raise ValueError(f"unknown tool {cls!r}; choose from {TOOL_CLASSES}")
    return MAKERS[cls](rng)


def build_tool(
    p,
    shape: ToolShape,
    position: tuple[float, float, float],
    orientation: tuple[float, float, float, float],
    mass: float,
    friction: float,
    static: bool = False,
    rolling_friction: float = 0.0005,
    spinning_friction: float = 0.001,
) -> int:
    """Create ``shape`` in pybullet client ``p`` as one multi-link body; returns its unique id.

    The parts share ``mass`` (kg) in proportion to their volumes; ``static``
    makes the body fixed (mass 0).
    """
    vols = np.array([pt.volume for pt in shape.parts])
    masses = np.maximum(mass * vols / vols.sum(), MIN_PART_MASS) if not static else np.zeros(len(vols))
    cols, viss = [], []
    for k, pt in enumerate(shape.parts):
        # The base link frame is the tool frame: the base part is offset inside it, links are placed in it.
        frame = {} if k else {"framePosition": list(pt.position), "frameOrientation": p.getQuaternionFromEuler(pt.rpy)}
        col_frame = {f"collision{a[0].upper()}{a[1:]}": v for a, v in frame.items()}
        vis_frame = {f"visual{a[0].upper()}{a[1:]}": v for a, v in frame.items()}
        if pt.shape == BOX:
            cols.append(p.createCollisionShape(p.GEOM_BOX, halfExtents=list(pt.size), **col_frame))
            viss.append(
                p.createVisualShape(p.GEOM_BOX, halfExtents=list(pt.size), rgbaColor=list(pt.color), **vis_frame)
            )
        elif pt.shape == CYLINDER:
            r, h = pt.size[0], pt.size[1]
            cols.append(p.createCollisionShape(p.GEOM_CYLINDER, radius=r, height=h, **col_frame))
            viss.append(p.createVisualShape(p.GEOM_CYLINDER, radius=r, length=h, rgbaColor=list(pt.color), **vis_frame))
        else:
            raise ValueError(f"unknown part shape {pt.shape!r}")
    links = shape.parts[1:]
    n = len(links)
    uid = p.createMultiBody(
        baseMass=float(masses[0]),
        baseCollisionShapeIndex=cols[0],
        baseVisualShapeIndex=viss[0],
        basePosition=list(position),
        baseOrientation=list(orientation),
        baseInertialFramePosition=list(shape.parts[0].position),
        linkMasses=[float(m) for m in masses[1:]],
        linkCollisionShapeIndices=cols[1:],
        linkVisualShapeIndices=viss[1:],
        linkPositions=[list(pt.position) for pt in links],
        linkOrientations=[p.getQuaternionFromEuler(pt.rpy) for pt in links],
        linkInertialFramePositions=[[0, 0, 0]] * n,
        linkInertialFrameOrientations=[[0, 0, 0, 1]] * n,
        linkParentIndices=[0] * n,
        linkJointTypes=[p.JOINT_FIXED] * n,
        linkJointAxis=[[0, 0, 1]] * n,
    )
    for link in range(-1, n):
        p.changeDynamics(
            uid,
            link,
            lateralFriction=friction,
            rollingFriction=rolling_friction,
            spinningFriction=spinning_friction,
        )
    return uid
