"""Mapping camera frames of any size to the network input and grasps back (numpy + OpenCV).

The shipped networks were trained on ``../shared/data/cornell-crops``: Cornell's
640x480 frames centre-cropped to 320x320 and resized to 224x224, i.e. at
``DEFAULT_SCALE = 224 / 320 = 0.7`` network pixels per camera pixel.  A frame
is therefore scaled by ``scale`` about its centre and centre-cropped (or
padded with grey) to the network's square input; a frame that is already at
the training scale (a Cornell crop) is sent with ``scale=1``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from grasp.geometry import wrap_angle

DEFAULT_SCALE = 224.0 / 320.0
# Cornell's frames: a Kinect-like camera (fx ~ 575 px) about 0.67 m above the table.
CORNELL_METRES_PER_PIXEL = 0.00116
PAD_VALUE = 114  # grey used where the frame does not cover the network input


def scale_for(metres_per_pixel: float, object_scale: float = DEFAULT_SCALE) -> float:
    """The ``scale`` (network px per frame px) that shows objects at a model's training size.

    ``metres_per_pixel``: what one frame pixel covers on the working surface (a camera
    ``d`` metres above it with focal length ``f`` px: ``d / f``); ``object_scale``: the
    model's network px per Cornell camera px (its ONNX metadata).
    """
    if not metres_per_pixel > 0 or not object_scale > 0:
        raise ValueError(f"need positive metres_per_pixel and object_scale, got {metres_per_pixel}, {object_scale}")
    return float(object_scale) * float(metres_per_pixel) / CORNELL_METRES_PER_PIXEL


@dataclass(frozen=True)
class Framing:
    """Similarity ``net = scale * frame + offset`` between frame and network pixels."""

    scale: float
    offset_x: float
    offset_y: float

    def to_net(self, rects: np.ndarray) -> np.ndarray:
        """Frame-pixel rectangles (N, 5) -> network-input pixels."""
        r = np.array(rects, dtype=np.float64).reshape(-1, 5)
        r[:, 0] = r[:, 0] * self.scale + self.offset_x
        r[:, 1] = r[:, 1] * self.scale + self.offset_y
        r[:, 2:4] *= self.scale
        return r

    def to_frame(self, rects: np.ndarray) -> np.ndarray:
        """Network-input rectangles (N, 5) -> frame pixels."""
        r = np.array(rects, dtype=np.float64).reshape(-1, 5)
        r[:, 0] = (r[:, 0] - self.offset_x) / self.scale
        r[:, 1] = (r[:, 1] - self.offset_y) / self.scale
        r[:, 2:4] /= self.scale
        r[:, 4] = wrap_angle(r[:, 4])
        return r


def frame_to_input(image: np.ndarray, size: int, scale: float = DEFAULT_SCALE) -> tuple[np.ndarray, Framing]:
    """Scale an RGB frame (H, W, 3) uint8 about its centre into a ``size`` x ``size`` input.

    Returns the network image (size, size, 3) uint8 and the framing that maps
    rectangles between the two.
    """
    if image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f"expected an RGB image (H, W, 3), got shape {image.shape}")
    if not scale > 0:
        raise ValueError(f"scale must be positive, got {scale}")
    h, w = image.shape[:2]
    if scale == 1.0 and (h, w) == (size, size):
        return np.ascontiguousarray(image), Framing(1.0, 0.0, 0.0)
    # whole-pixel offsets: at scale 1 the input is an exact crop / pad of the frame
    ox, oy = math.floor((size - scale * w) / 2), math.floor((size - scale * h) / 2)
    framing = Framing(float(scale), float(ox), float(oy))
    # One warp computes only the size x size output pixels (bilinear; the scales here are
    # within 2x, where area averaging buys nothing visible): 6x cheaper than resize-then-crop.
    m = np.array([[scale, 0.0, framing.offset_x], [0.0, scale, framing.offset_y]])
    out = cv2.warpAffine(image, m, (size, size), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                         borderValue=(PAD_VALUE, PAD_VALUE, PAD_VALUE))
    return out, framing
