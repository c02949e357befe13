"""Setup families: the cameras, lights and cells that scenes are drawn from beyond the nominal one.

The nominal setup (no family: ``sim.randomise``'s own ranges) is one simulated
camera 0.60-0.70 m above the table, tilted at most 3 degrees, its frames sent to
the networks at the nominal scale.  A family widens the draw the way users
mount their cameras (issue 29): camera height, tilt from vertical in any
direction, field of view, image size, light colour, object size and friction.
Scenes of a family are framed as a real cell frames them: by the metres per
pixel at the table that its calibration reports, which is off by up to
``calibration_error`` (log-uniform), so a net trained on them does not depend on
an exact calibration.

``wide`` makes training data and the validation scenes that choose models;
``high-tilt`` (a high mount tilted beyond the training range, with one
friction and light) is held out for reporting only: nothing is chosen on it.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np


@dataclass(frozen=True)
class Setup:
    """Ranges (lo, hi) drawn uniformly per scene unless a field says otherwise."""

    name: str
    camera_height: tuple[float, float]  # m from the table along the optical axis
    tilt_deg: tuple[float, float]  # the optical axis' angle from vertical, towards any azimuth
    fov_deg: tuple[float, float]  # vertical field of view
    image_sizes: tuple[int, ...]  # square frames, pixels, one drawn
    object_scale: tuple[float, float]  # multiplier of every object's catalogue scale, log-uniform per object
    friction: tuple[float, float]  # lateral friction of every object
    light_saturation: float  # the light colour's largest saturation (0: white)
    calibration_error: float  # relative error of the calibrated metres per pixel, log-uniform within +-

    def validate(self) -> None:
        """Raise ``ValueError`` naming the first field out of range."""
        for name in ("camera_height", "tilt_deg", "fov_deg", "object_scale", "friction"):
            lo, hi = getattr(self, name)
            if not 0 <= lo <= hi:
                raise ValueError(f"setup {self.name}: {name} must be a range 0 <= lo <= hi, got {lo}-{hi}")
        if self.camera_height[0] <= 0 or self.object_scale[0] <= 0 or not self.fov_deg[1] < 180:
            raise ValueError(f"setup {self.name}: camera height, object scale and field of view must be positive")
        if self.tilt_deg[1] >= 90 or not self.image_sizes or min(self.image_sizes) < 32:
            raise ValueError(f"setup {self.name}: tilt must stay below 90 degrees, images at least 32 px")
        if not 0 <= self.light_saturation <= 1 or not 0 <= self.calibration_error < 1:
            raise ValueError(f"setup {self.name}: light saturation within 0-1, calibration error within 0-1")

    def to_dict(self) -> dict:
        return asdict(self)


SETUPS: dict[str, Setup] = {
    s.name: s
    for s in (
        # a hand camera 0.25 m above the table to a high fixed mount 0.9 m, tilted up to 25 degrees
        Setup("wide", (0.25, 0.9), (0.0, 25.0), (40.0, 65.0), (224, 320, 400), (0.4, 2.5), (0.2, 1.0), 0.5, 0.1),
        # held out: higher and more tilted than any training scene, one friction, a narrow lens
        Setup("high-tilt", (0.9, 1.1), (25.0, 32.0), (35.0, 50.0), (256, 360), (0.5, 2.0), (0.6, 0.6), 0.3, 0.1),
    )
}
TRAINING_SETUPS = ("wide",)  # the families data generation and validation may draw from
HELDOUT_SETUPS = ("high-tilt",)  # reported only


def setup_named(name: str) -> Setup:
    """The setup family ``name``; ``ValueError`` listing the known ones otherwise."""
    if name not in SETUPS:
        raise ValueError(f"unknown setup {name!r}; known: {', '.join(SETUPS)}")
    return SETUPS[name]


def log_uniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    """Log-uniform in [lo, hi]; no draw for a single value."""
    if lo == hi:
        return float(lo)
    return float(np.exp(rng.uniform(np.log(lo), np.log(hi))))


def draw_tilt(rng: np.random.Generator, setup: Setup) -> tuple[float, float]:
    """A tilt (about x, about y) in radians (``sim.camera.Camera.top_down``'s) that puts the optical axis
    an angle within ``setup.tilt_deg`` from vertical, towards a uniform azimuth."""
    t = np.deg2rad(rng.uniform(*setup.tilt_deg))
    azimuth = rng.uniform(0, 2 * np.pi)
    # top_down's up vector is (sin ay cos ax, -sin ax, cos ay cos ax): solve for (sin t cos a, sin t sin a, cos t)
    ax = -np.arcsin(np.sin(t) * np.sin(azimuth))
    ay = np.arcsin(np.clip(np.sin(t) * np.cos(azimuth) / np.cos(ax), -1.0, 1.0))
    return float(ax), float(ay)


def calibration_factor(rng: np.random.Generator, setup: Setup) -> float:
    """The factor by which a cell's calibrated metres per pixel misses the truth."""
    e = setup.calibration_error
    return log_uniform(rng, 1 / (1 + e), 1 + e)
