"""mAP@0.5 (grasp.evaluation.detection) on hand-checked cases."""

from __future__ import annotations

import math

import numpy as np
import pytest

from grasp.evaluation.detection import average_precision, mean_average_precision

BOX_A = [0, 0, 10, 10]
BOX_B = [20, 20, 40, 40]


def _p(boxes, scores, cls):
    return np.array(boxes, float).reshape(-1, 4), np.array(scores, float), np.array(cls, int)


def _g(boxes, cls):
    return np.array(boxes, float).reshape(-1, 4), np.array(cls, int)


def test_perfect_detections_give_map_one():
    gts = [_g([BOX_A, BOX_B], [0, 1]), _g([BOX_B], [1])]
    preds = [_p([BOX_A, BOX_B], [0.9, 0.8], [0, 1]), _p([BOX_B], [0.7], [1])]
    r = mean_average_precision(preds, gts, 3)
    assert r["map"] == pytest.approx(1.0)
    assert math.isnan(r["ap"][2])  # no ground truth: left out of the mean


def test_false_positive_ranked_first_halves_precision():
    # class 0: a false positive (score .9) then the true positive (.8): precision 1/2 at recall 1 -> AP .5
    gts = [_g([BOX_A], [0])]
    preds = [_p([BOX_B, [1, 0, 11, 10]], [0.9, 0.8], [0, 0])]
    assert mean_average_precision(preds, gts, 1)["map"] == pytest.approx(0.5)


def test_duplicates_and_wrong_class_and_iou_threshold():
    gts = [_g([BOX_A, BOX_B], [0, 0])]
    # a duplicate of A (false positive, second match), B detected as class 1 (no help for class 0)
    preds = [_p([BOX_A, BOX_A, BOX_B], [0.9, 0.8, 0.7], [0, 0, 1])]
    r = mean_average_precision(preds, gts, 2)
    assert r["ap"][0] == pytest.approx(0.5)  # recall stops at 1/2 with precision 1
    assert math.isnan(r["ap"][1])
    shifted = [_p([[4, 0, 14, 10]], [0.9], [0])]  # IoU 6/14 < 0.5
    assert mean_average_precision(shifted, [_g([BOX_A], [0])], 1)["map"] == 0.0
    assert mean_average_precision(shifted, [_g([BOX_A], [0])], 1, iou_threshold=0.4)["map"] == 1.0


def test_all_point_interpolation():
    # recall .5 at precision 1, then recall 1 at precision 2/3 (monotone envelope)
    assert average_precision(np.array([0.5, 0.5, 1.0]), np.array([1.0, 0.5, 2 / 3])) == pytest.approx(0.5 + 0.5 * 2 / 3)


def test_length_mismatch_is_an_error():
    with pytest.raises(ValueError):
        mean_average_precision([], [_g([BOX_A], [0])], 1)


def test_threshold_rule_no_false_found():
    from grasp.evaluation.detection import no_false_found_threshold

    assert no_false_found_threshold([0.12, 0.621, 0.3]) == 0.63  # above the worst absent score, 0.01 grid
    assert no_false_found_threshold([0.2, 0.62]) == 0.63  # a score on the grid is itself excluded
    assert no_false_found_threshold([0.05], step=0.1) == 0.1
    assert no_false_found_threshold([]) == 0.01
    t = no_false_found_threshold([0.44, 0.5])
    assert not any(s >= t for s in [0.44, 0.5])
    with pytest.raises(ValueError):
        no_false_found_threshold([0.1], step=0)


def test_per_class_threshold_rule():
    from grasp.evaluation.detection import per_class_thresholds

    # absent-tool requests per class: the file is seen on a screwdriver at 0.62, the spanner at most 0.43
    absent = {"file": [0.1, 0.62, 0.3], "spanner": [0.43, 0.2], "hammer": [0.57], "wrench": []}
    t = per_class_thresholds(absent, ["file", "spanner", "hammer", "wrench", "pliers"], fallback=0.63)
    assert t == {"file": 0.63, "spanner": 0.44, "hammer": 0.58, "wrench": 0.63, "pliers": 0.63}  # never absent: global
    for c, scores in absent.items():  # no absent request of a class is found at its own threshold
        assert not any(s >= t[c] for s in scores)
    assert per_class_thresholds({"a": [0.05]}, ["a"], 0.5, step=0.1) == {"a": 0.1}
