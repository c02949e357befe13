"""grasp.evaluation.metrics: the rectangle metric on hand-computed cases."""

from __future__ import annotations

import numpy as np
import pytest

from grasp.evaluation.metrics import ANGLE_THRESHOLD, IOU_THRESHOLD, correct, size_ratio, topk_accuracy
from grasp.geometry import rect_iou

GT = np.array([[100.0, 100.0, 40.0, 20.0, 0.0]])


def shifted(dx: float, rect: np.ndarray = GT) -> np.ndarray:
    out = rect.copy()
    out[:, 0] += dx
    return out


def deg(x: float) -> float:
    return float(np.deg2rad(x))


def test_thresholds_are_the_papers():
    assert IOU_THRESHOLD == 0.25
    assert pytest.approx(deg(30.0)) == ANGLE_THRESHOLD


@pytest.mark.parametrize(("dx", "ok"),
                         [(23.9, True), (24.1, False), (-23.9, True), (0.0, True), (40.0, False)])
def test_iou_just_above_and_below_a_quarter(dx, ok):
    # Two 40 x 20 boxes shifted by dx along x: IoU = (40 - dx) / (40 + dx), 0.25 at dx = 24.
    pred = shifted(dx)
    assert rect_iou(pred, GT)[0] == pytest.approx((40 - abs(dx)) / (40 + abs(dx)))
    assert correct(pred, GT).tolist() == [ok]


def test_iou_threshold_is_strict():
    """An IoU of exactly 0.25 is not enough: the metric asks for IoU > 0.25."""
    gt = np.array([[100.0, 100.0, 40.0, 40.0, 0.0]])
    quarter = np.array([[100.0, 100.0, 20.0, 20.0, 0.0]])  # 400 / 1600, exact in floating point
    assert rect_iou(quarter, gt)[0] == 0.25
    assert correct(quarter, gt).tolist() == [False]
    assert correct(quarter, gt, iou_threshold=0.2499).tolist() == [True]


@pytest.mark.parametrize(("angle", "ok"), [(29.0, True), (31.0, False), (-29.0, True), (-31.0, False)])
def test_angle_just_below_and_above_thirty_degrees(angle, ok):
    gt = np.array([[100.0, 100.0, 60.0, 20.0, 0.0]])
    pred = gt.copy()
    pred[0, 4] = deg(angle)
    assert rect_iou(pred, gt)[0] > 0.4  # the overlap passes; the angle decides
    assert correct(pred, gt).tolist() == [ok]


def test_angle_difference_wraps_around_pi():
    gt = np.array([[100.0, 100.0, 60.0, 20.0, deg(85.0)]])
    pred = gt.copy()
    pred[0, 4] = deg(-80.0)  # 15 degrees away across +-90
    assert correct(pred, gt).tolist() == [True]
    pred[0, 4] = deg(-50.0)  # 45 degrees away
    assert correct(pred, gt).tolist() == [False]


def test_theta_and_theta_plus_pi_score_the_same():
    rng = np.random.default_rng(0)
    gt = np.column_stack([rng.uniform(80, 120, (5, 2)), rng.uniform(20, 40, (5, 2)),
                          rng.uniform(-1.5, 1.5, 5)])
    preds = np.column_stack([rng.uniform(80, 120, (50, 2)), rng.uniform(20, 40, (50, 2)),
                             rng.uniform(-1.5, 1.5, 50)])
    turned = preds.copy()
    turned[:, 4] += np.pi
    ok = correct(preds, gt)
    assert 0 < ok.sum() < len(ok)
    assert np.array_equal(correct(turned, gt), ok)
    assert np.array_equal(correct(preds, gt, overlap="scorerect"), correct(turned, gt, overlap="scorerect"))


def test_any_ground_truth_can_match():
    gts = np.vstack([shifted(200.0), GT])
    assert correct(np.vstack([GT, shifted(-300.0)]), gts).tolist() == [True, False]


def test_topk_accuracy():
    right, wrong = GT, shifted(100.0)
    preds = [
        np.vstack([wrong, wrong, right, wrong, wrong]),  # right at rank 3: top-5 only
        np.vstack([right, wrong]),  # right at rank 1
        np.vstack([wrong] * 5 + [right]),  # right at rank 6: neither
        np.zeros((0, 5)),  # no prediction: wrong
    ]
    acc = topk_accuracy(preds, [GT] * 4)
    assert acc == {"top1": pytest.approx(1 / 4), "top5": pytest.approx(2 / 4)}
    assert topk_accuracy(preds, [GT] * 4, ks=(1, 2, 3)) == {"top1": 0.25, "top2": 0.25, "top3": 0.5}


def test_topk_input_checks():
    with pytest.raises(ValueError, match="prediction lists"):
        topk_accuracy([GT], [GT, GT])
    with pytest.raises(ValueError, match="no images"):
        topk_accuracy([], [])
    with pytest.raises(ValueError, match="unknown overlap"):
        correct(GT, GT, overlap="dice")
    assert correct(np.zeros((0, 5)), GT).shape == (0,)
    assert correct(GT, np.zeros((0, 5))).tolist() == [False]


def test_scorerect_small_prediction_inside_large_ground_truth():
    # pred 18 x 18 inside gt 40 x 40: IoU = 324 / 1600 = 0.2025 (wrong); ScoreRect = 324 / 324 = 1 (right)
    gt = np.array([[100.0, 100.0, 40.0, 40.0, 0.0]])
    pred = np.array([[100.0, 100.0, 18.0, 18.0, 0.0]])
    assert rect_iou(pred, gt)[0] == pytest.approx(324 / 1600)
    assert correct(pred, gt, overlap="iou").tolist() == [False]
    assert correct(pred, gt, overlap="scorerect").tolist() == [True]
    # and the reverse (large prediction around a small ground truth) is wrong for both: 324 / 1600
    assert correct(gt, pred, overlap="scorerect").tolist() == [False]


def test_scorerect_partial_overlap():
    # 20 x 20 boxes shifted by 14: intersection 6 x 20 = 120;
    # IoU = 120 / 680 = 0.176 (wrong), ScoreRect = 120 / 400 = 0.3 (right)
    gt = np.array([[100.0, 100.0, 20.0, 20.0, 0.0]])
    pred = shifted(14.0, gt)
    assert correct(pred, gt, overlap="iou").tolist() == [False]
    assert correct(pred, gt, overlap="scorerect").tolist() == [True]
    # at 16 both fail: 80 / 400 = 0.2
    assert correct(shifted(16.0, gt), gt, overlap="scorerect").tolist() == [False]
    acc_iou = topk_accuracy([pred], [gt], overlap="iou")
    acc_sr = topk_accuracy([pred], [gt], overlap="scorerect")
    assert acc_iou["top1"] == 0.0 and acc_sr["top1"] == 1.0


def test_size_ratio_is_the_median_over_images_against_the_nearest_label():
    gt = np.array([[50.0, 50.0, 40.0, 20.0, 0.0], [150.0, 150.0, 80.0, 40.0, 0.0]])
    preds = [np.array([[52.0, 50.0, 20.0, 10.0, 0.0], [150.0, 150.0, 80.0, 40.0, 0.0]]),  # top-1 half size
             np.array([[149.0, 151.0, 80.0, 60.0, 0.3]]),  # nearest is the second label
             np.array([[50.0, 50.0, 40.0, 20.0, 0.0]])]
    r = size_ratio(preds, [gt, gt, gt])
    assert r == {"w_ratio": 1.0, "h_ratio": 1.0}
    r = size_ratio(preds[:2], [gt, gt])
    assert r["w_ratio"] == pytest.approx(0.75) and r["h_ratio"] == pytest.approx(1.0)
    with pytest.raises(ValueError, match="no image"):
        size_ratio([np.zeros((0, 5))], [gt])
