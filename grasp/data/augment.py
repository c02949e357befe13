"""Image + rectangle augmentation (paper §3.1), applied consistently to both (numpy + OpenCV).

Random rotation, scale and translation (one affine warp, the uncovered border
filled with a random background colour), optionally a left-right mirror (with
rotation, every one of the square's eight symmetries), illumination (per-channel gain and
offset) and Gaussian noise.  ``cv2.getRotationMatrix2D``'s positive angle turns
the image counter-clockwise as seen, the same sense as ``theta``, so a
rectangle's angle grows by the rotation angle.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import cv2
import numpy as np

from grasp.geometry import wrap_angle


@dataclass
class AugmentConfig:
    """Ranges of the random draws; ``AugmentConfig.off()`` disables everything."""

    rotation_deg: float = 180.0
    scale_range: tuple[float, float] = (0.85, 1.15)
    translate_px: float = 20.0
    gain_range: tuple[float, float] = (0.75, 1.25)
    offset_range: float = 20.0
    noise_std_max: float = 8.0
    background: bool = True
    mirror: float = 0.0  # probability of a left-right mirror (x -> W - 1 - x, theta -> -theta)

    @classmethod
    def off(cls) -> AugmentConfig:
        return cls(0.0, (1.0, 1.0), 0.0, (1.0, 1.0), 0.0, 0.0, False, 0.0)

    def to_dict(self) -> dict:
        return asdict(self)


def affine_rects(rects: np.ndarray, m: np.ndarray, scale: float, angle_rad: float) -> np.ndarray:
    """Apply the similarity ``m`` (2x3; rotation ``angle_rad`` CCW as seen, ``scale``) to rects (N, 5)."""
    r = np.array(rects, dtype=np.float64).reshape(-1, 5)
    xy = np.column_stack([r[:, :2], np.ones(len(r))]) @ m.T
    return np.column_stack([xy, r[:, 2:4] * scale, wrap_angle(r[:, 4] + angle_rad)])


def augment(image: np.ndarray, rects: list[np.ndarray], rng: np.random.Generator,
            cfg: AugmentConfig) -> tuple[np.ndarray, list[np.ndarray]]:
    """Randomly transform an RGB image (H, W, 3) uint8 and every rect array (N_i, 5) with it."""
    h, w = image.shape[:2]
    angle = rng.uniform(-cfg.rotation_deg, cfg.rotation_deg)
    scale = rng.uniform(*cfg.scale_range)
    m = cv2.getRotationMatrix2D((w / 2, h / 2), angle, scale)
    m[:, 2] += rng.uniform(-cfg.translate_px, cfg.translate_px, 2)
    border = tuple(int(c) for c in rng.integers(0, 256, 3)) if cfg.background else (0, 0, 0)
    out = cv2.warpAffine(image, m, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                         borderValue=border)
    out = out.astype(np.float32)
    gain = rng.uniform(*cfg.gain_range, 3).astype(np.float32)
    offset = rng.uniform(-cfg.offset_range, cfg.offset_range, 3).astype(np.float32)
    out = out * gain + offset
    if cfg.noise_std_max > 0:
        out += rng.normal(0, rng.uniform(0, cfg.noise_std_max), out.shape).astype(np.float32)
    out = np.clip(out, 0, 255).astype(np.uint8)
    moved = [affine_rects(r, m, scale, np.deg2rad(angle)) for r in rects]
    if cfg.mirror and rng.uniform() < cfg.mirror:
        out = np.ascontiguousarray(out[:, ::-1])
        moved = [np.column_stack([w - 1 - r[:, 0], r[:, 1:4], wrap_angle(-r[:, 4])]) for r in moved]
    return out, moved
