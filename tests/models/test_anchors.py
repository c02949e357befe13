"""grasp.models.anchors: k-means anchors on (w, h, theta) with theta periodic in pi."""

from __future__ import annotations

import numpy as np
import pytest

from grasp.geometry import angle_diff
from grasp.models.anchors import angle_anchors, kmeans_anchors

CLUSTERS = np.array([[60.0, 20.0, 0.0], [30.0, 30.0, np.pi / 4], [20.0, 10.0, -np.pi / 3]])


def rects_around(clusters: np.ndarray, n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    k = rng.integers(0, len(clusters), n)
    c = clusters[k]
    return np.column_stack([rng.uniform(0, 224, (n, 2)), c[:, 0] * rng.uniform(0.95, 1.05, n),
                            c[:, 1] * rng.uniform(0.95, 1.05, n), c[:, 2] + rng.normal(0, 0.03, n)])


def test_recovers_separated_clusters_sorted_by_theta():
    anchors = kmeans_anchors(rects_around(CLUSTERS, 600), 3, seed=1)
    assert anchors.shape == (3, 3)
    assert np.all(np.diff(anchors[:, 2]) >= 0)
    want = CLUSTERS[np.argsort(CLUSTERS[:, 2])]
    assert np.allclose(anchors[:, :2], want[:, :2], rtol=0.03)
    assert np.allclose(angle_diff(anchors[:, 2], want[:, 2]), 0.0, atol=0.02)


def test_theta_is_periodic_in_pi():
    """Rectangles at +89 and -89 degrees are one cluster near +-90, not two, and not one at 0."""
    clusters = np.array([[40.0, 20.0, np.deg2rad(89.0)], [40.0, 20.0, np.deg2rad(-89.0)], [20.0, 20.0, 0.0]])
    anchors = kmeans_anchors(rects_around(clusters, 400, seed=2), 2, seed=0)
    near_vertical = anchors[np.argmax(anchors[:, 0])]
    assert angle_diff(near_vertical[2], np.pi / 2) < np.deg2rad(3.0)
    assert np.all((anchors[:, 2] >= -np.pi / 2) & (anchors[:, 2] < np.pi / 2))


def test_anchor_angles_stay_in_the_convention_range():
    """A cluster symmetric about +-90 degrees averages to exactly 90: wrapped to -pi/2, never +pi/2."""
    d = np.deg2rad(10.0)
    rects = np.array([[0.0, 0.0, 40.0, 20.0, np.pi / 2 - d], [0.0, 0.0, 40.0, 20.0, -np.pi / 2 + d]])
    anchors = kmeans_anchors(rects, 1)
    assert angle_diff(anchors[0, 2], np.pi / 2) == pytest.approx(0.0, abs=1e-9)
    assert -np.pi / 2 <= anchors[0, 2] < np.pi / 2


def test_seeded_and_input_checks():
    rects = rects_around(CLUSTERS, 300, seed=3)
    assert np.array_equal(kmeans_anchors(rects, 4, seed=5), kmeans_anchors(rects, 4, seed=5))
    with pytest.raises(ValueError, match="at least 3"):
        kmeans_anchors(rects[:2], 3)
    tiny = rects.copy()
    tiny[:, 2] = 0.5  # sizes <= 1 px are ignored
    with pytest.raises(ValueError, match="positive size"):
        kmeans_anchors(tiny, 2)


def test_angle_anchors_are_the_median_size_at_even_angles():
    rects = rects_around(CLUSTERS, 600, seed=2)
    anchors = angle_anchors(rects, 6)
    assert np.allclose(anchors[:, 0], np.median(rects[:, 2])) and np.allclose(anchors[:, 1], np.median(rects[:, 3]))
    assert np.allclose(np.diff(anchors[:, 2]), np.pi / 6)
    assert anchors[0, 2] >= -np.pi / 2 and anchors[-1, 2] < np.pi / 2
    with pytest.raises(ValueError, match="positive size"):
        angle_anchors(np.zeros((3, 5)), 6)
