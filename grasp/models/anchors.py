"""Anchors by k-means on the (w, h, theta) of training labels (numpy).

Theta is periodic with period pi, so it is embedded as (cos 2θ, sin 2θ) scaled
by ``ANGLE_WEIGHT``; w and h enter as logarithms so that the clusters follow
relative, not absolute, size differences.
"""

from __future__ import annotations

import numpy as np

from grasp.geometry import wrap_angle

ANGLE_WEIGHT = 1.0
KMEANS_ITERS = 50


def _embed(whth: np.ndarray) -> np.ndarray:
    w, h, t = whth[:, 0], whth[:, 1], whth[:, 2]
    return np.column_stack([np.log(w), np.log(h), ANGLE_WEIGHT * np.cos(2 * t), ANGLE_WEIGHT * np.sin(2 * t)])


def kmeans_anchors(rects: np.ndarray, k: int, seed: int = 0) -> np.ndarray:
    """Cluster rectangles (N, 5) into ``k`` anchors (k, 3) of (w, h, theta), sorted by theta."""
    r = np.asarray(rects, dtype=np.float64).reshape(-1, 5)
    r = r[(r[:, 2] > 1) & (r[:, 3] > 1)]
    if len(r) < k:
        raise ValueError(f"k-means needs at least {k} rectangles with positive size, got {len(r)}")
    x = _embed(r[:, 2:5])
    rng = np.random.default_rng(seed)
    centres = x[rng.choice(len(x), k, replace=False)]
    for _ in range(KMEANS_ITERS):
        assign = np.argmin(((x[:, None, :] - centres[None]) ** 2).sum(-1), axis=1)
        new = np.array([x[assign == j].mean(0) if np.any(assign == j) else centres[j] for j in range(k)])
        if np.allclose(new, centres):
            break
        centres = new
    # arctan2 / 2 lies in (-pi/2, pi/2]; wrap to the convention's [-pi/2, pi/2)
    anchors = np.column_stack([np.exp(centres[:, 0]), np.exp(centres[:, 1]),
                               wrap_angle(0.5 * np.arctan2(centres[:, 3], centres[:, 2]))])
    return anchors[np.argsort(anchors[:, 2])]


def even_angles(k: int) -> np.ndarray:
    """``k`` grasp angles (k,) evenly spaced over [-pi/2, pi/2), each at the centre of its 180/k-degree sector."""
    return -np.pi / 2 + (np.arange(k) + 0.5) * np.pi / k


def angle_anchors(rects: np.ndarray, k: int) -> np.ndarray:
    """One size (the median w and h of ``rects`` (N, 5)) at ``k`` evenly spaced angles: (k, 3) of
    (w, h, theta), sorted by theta.  FCGN's design: the size is left to the regression, angles are
    covered uniformly (k-means on size and angle together couples the two)."""
    r = np.asarray(rects, dtype=np.float64).reshape(-1, 5)
    r = r[(r[:, 2] > 1) & (r[:, 3] > 1)]
    if not len(r):
        raise ValueError("angle anchors need at least one rectangle with positive size")
    w, h = np.median(r[:, 2]), np.median(r[:, 3])
    return np.column_stack([np.full(k, w), np.full(k, h), even_angles(k)])
