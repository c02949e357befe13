"""grasp.postprocess: rotated NMS, ranking, thresholds and the JSON grasp records."""

from __future__ import annotations

import json

import numpy as np
import pytest

from grasp.geometry import rect_iou, to_corners
from grasp.postprocess import DEFAULT_NMS_IOU, grasps_to_json, rank_grasps, rotated_nms

BAR = [100.0, 100.0, 60.0, 20.0, 0.3]


def test_nms_drops_a_duplicate_and_keeps_a_crossed_grasp():
    duplicate = [101.0, 100.5, 58.0, 20.0, 0.32]
    crossed = [100.0, 100.0, 60.0, 20.0, 0.3 + np.pi / 2]  # overlaps, but a different grasp
    rects = np.array([BAR, duplicate, crossed])
    assert rect_iou(rects[[0]], rects[[1]])[0] > 0.8
    assert 0 < rect_iou(rects[[0]], rects[[2]])[0] < DEFAULT_NMS_IOU  # 400 / 2000 = 0.2
    ranked = rank_grasps(rects, np.array([0.9, 0.8, 0.7]))
    assert np.allclose(ranked.rects, rects[[0, 2]])
    assert np.allclose(ranked.scores, [0.9, 0.7])
    # the best-scoring one of the duplicates survives, whatever its position
    ranked = rank_grasps(rects, np.array([0.5, 0.8, 0.7]))
    assert np.allclose(ranked.rects, rects[[1, 2]])


def test_ranked_by_score_with_top_k_and_min_score():
    rng = np.random.default_rng(0)
    rects = np.column_stack([rng.uniform(0, 2000, (40, 2)), np.full((40, 2), 20.0), rng.uniform(-1, 1, 40)])
    scores = rng.uniform(0, 1, 40)
    ranked = rank_grasps(rects, scores, top_k=10)
    order = np.argsort(-scores)[:10]
    assert np.allclose(ranked.scores, scores[order]) and np.allclose(ranked.rects, rects[order])
    kept = rank_grasps(rects, scores, top_k=100, min_score=0.5)
    assert np.all(kept.scores >= 0.5) and len(kept.scores) == np.sum(scores >= 0.5)
    assert np.all(np.diff(kept.scores) <= 0)
    assert len(rank_grasps(rects, scores, top_k=0).scores) == 0
    assert len(rank_grasps(rects, scores, min_score=2.0).scores) == 0


def test_pre_nms_keeps_the_best_candidates():
    rects = np.column_stack([np.arange(50) * 100.0, np.zeros(50), np.full((50, 2), 10.0), np.zeros(50)])
    scores = np.linspace(0.01, 0.99, 50)
    ranked = rank_grasps(rects, scores, top_k=50, pre_nms=5)
    assert np.allclose(ranked.scores, scores[::-1][:5])


def test_non_finite_candidates_are_dropped():
    rects = np.array([BAR, [np.nan, 0, 10, 10, 0], [300.0, 300, 10, 10, 0]])
    scores = np.array([0.5, 0.9, np.nan])
    ranked = rank_grasps(rects, scores)
    assert np.allclose(ranked.rects, [BAR]) and np.allclose(ranked.scores, [0.5])


def test_rotated_nms_indices():
    rects = np.array([BAR, BAR, [400.0, 400.0, 10.0, 10.0, 0.0]])
    assert rotated_nms(rects, np.array([0.1, 0.3, 0.2]), 0.5, 10).tolist() == [1, 2]
    assert rotated_nms(rects, np.array([0.1, 0.3, 0.2]), 0.5, 1).tolist() == [1]
    assert rotated_nms(np.zeros((0, 5)), np.zeros(0), 0.5, 10).tolist() == []


def test_grasps_to_json_fields_and_corner_order():
    rects = np.array([BAR, [10.0, 20.0, 30.0, 8.0, -1.2]])
    records = grasps_to_json(rects, np.array([0.9, 0.4]))
    json.dumps(records)  # plain JSON types only
    assert [set(r) for r in records] == [{"center", "width", "height", "angle", "score", "corners"}] * 2
    for rec, rect, corners in zip(records, rects, to_corners(rects), strict=True):
        assert rec["center"] == pytest.approx(rect[:2].tolist())
        assert (rec["width"], rec["height"], rec["angle"]) == pytest.approx(tuple(rect[2:5]))
        c = np.array(rec["corners"])
        assert c.shape == (4, 2) and np.allclose(c, corners)
        opening = c[1] - c[0]  # p0 -> p1: the opening edge, length width, along (cos t, -sin t)
        assert np.allclose(opening, rect[2] * np.array([np.cos(rect[4]), -np.sin(rect[4])]))
        assert np.linalg.norm(c[2] - c[1]) == pytest.approx(rect[3])
    assert [r["score"] for r in records] == pytest.approx([0.9, 0.4])
    assert grasps_to_json(np.zeros((0, 5)), np.zeros(0)) == []


def _reference_nms(rects: np.ndarray, scores: np.ndarray, threshold: float, max_out: int) -> list[int]:
    """Textbook greedy NMS over the full pairwise IoU matrix."""
    n = len(rects)
    iou = rect_iou(np.repeat(rects, n, axis=0), np.tile(rects, (n, 1))).reshape(n, n) if n else np.zeros((0, 0))
    keep: list[int] = []
    for i in np.argsort(-scores, kind="stable"):
        if len(keep) < max_out and all(iou[i, k] <= threshold for k in keep):
            keep.append(int(i))
    return keep


@pytest.mark.parametrize("seed", range(6))
def test_rotated_nms_equals_textbook_greedy_nms(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(0, 60))
    # clustered candidates, as a grasp map gives them, so that many pairs overlap
    centres = rng.uniform(0, 100, (3, 2))[rng.integers(0, 3, n)] + rng.normal(0, 6, (n, 2))
    rects = np.column_stack([centres, rng.uniform(5, 40, (n, 2)), rng.uniform(-2, 2, n)])
    scores = rng.random(n)
    for max_out in (1, 5, 100):
        for threshold in (0.1, 0.3, 0.7):
            assert rotated_nms(rects, scores, threshold, max_out).tolist() == _reference_nms(
                rects, scores, threshold, max_out)
