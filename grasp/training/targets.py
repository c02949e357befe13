"""Multi-grasp training targets (paper §3.3): label and offset maps from labelled rectangles (numpy).

For each positive rectangle, the anchor of the patch holding its centre that
overlaps it most (oriented IoU with the anchor placed at the rectangle's
centre) is labelled +1 and given the offsets that turn it into the rectangle;
negative rectangles label their closest anchor -1; every other anchor is 0.
With ``ignore_radius`` r > 0, the same anchor in the (2r+1)^2 patches around a
positive's patch is labelled ``IGNORE`` (no classification loss) unless it has a
label already: a neighbour of a labelled grasp is often a good, unlabelled grasp.
"""

from __future__ import annotations

import numpy as np

from grasp.geometry import rect_iou, wrap_angle

POSITIVE, NEGATIVE, BACKGROUND, IGNORE = 1, -1, 0, 2


def closest_anchor(rects: np.ndarray, anchors: np.ndarray) -> np.ndarray:
    """Index (N,) of the anchor (NA, 3) that best overlaps each rectangle (N, 5) at its centre."""
    n, na = len(rects), len(anchors)
    placed = np.column_stack([np.repeat(rects[:, :2], na, axis=0), np.tile(anchors, (n, 1))])
    iou = rect_iou(np.repeat(rects, na, axis=0), placed).reshape(n, na)
    return np.argmax(iou, axis=1)


def encode(rects: np.ndarray, anchors: np.ndarray, idx: np.ndarray, cells: np.ndarray,
           stride: int) -> np.ndarray:
    """Offsets (N, 5) that decode anchor ``idx`` at patch ``cells`` (N, 2 as col, row) into ``rects``."""
    a = anchors[idx]
    centre = (cells + 0.5) * stride
    return np.column_stack([
        (rects[:, 0] - centre[:, 0]) / stride,
        (rects[:, 1] - centre[:, 1]) / stride,
        np.log(rects[:, 2] / a[:, 0]),
        np.log(rects[:, 3] / a[:, 1]),
        wrap_angle(rects[:, 4] - a[:, 2]),
    ])


def build_targets(positives: np.ndarray, negatives: np.ndarray, anchors: np.ndarray, grid: int,
                  stride: int, ignore_radius: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Label map (NA, grid, grid) int8 in {+1, -1, 0, IGNORE} and offsets (NA, 5, grid, grid) float32."""
    na = len(anchors)
    labels = np.zeros((na, grid, grid), dtype=np.int8)
    offsets = np.zeros((na, 5, grid, grid), dtype=np.float32)
    for rects, value in ((negatives, NEGATIVE), (positives, POSITIVE)):
        r = np.asarray(rects, dtype=np.float64).reshape(-1, 5)
        r = r[(r[:, 2] > 0) & (r[:, 3] > 0)]
        cells = np.floor(r[:, :2] / stride).astype(np.int64)
        inside = np.all((cells >= 0) & (cells < grid), axis=1)
        r, cells = r[inside], cells[inside]
        if not len(r):
            continue
        idx = closest_anchor(r, anchors)
        labels[idx, cells[:, 1], cells[:, 0]] = value
        if value == POSITIVE and ignore_radius:
            _ignore_around(labels, idx, cells, ignore_radius)
        if value == POSITIVE:
            offsets[idx, :, cells[:, 1], cells[:, 0]] = encode(r, anchors, idx, cells, stride)
    return labels, offsets


def _ignore_around(labels: np.ndarray, idx: np.ndarray, cells: np.ndarray, radius: int) -> None:
    """Mark anchor ``idx`` of the background patches within ``radius`` of ``cells`` (col, row) IGNORE."""
    grid = labels.shape[-1]
    for dy in range(-radius, radius + 1):
        for dx in range(-radius, radius + 1):
            c, r = cells[:, 0] + dx, cells[:, 1] + dy
            ok = (c >= 0) & (c < grid) & (r >= 0) & (r < grid)
            a, r, c = idx[ok], r[ok], c[ok]
            bg = labels[a, r, c] == BACKGROUND
            labels[a[bg], r[bg], c[bg]] = IGNORE
