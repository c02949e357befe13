"""Object-conditioned grasp selection (grasp.objects): instance filtering, rules, ranking, not found."""

from __future__ import annotations

import numpy as np
import pytest

from grasp.objdet_post import ObjectBoxes
from grasp.objects import (
    UnknownObjectError,
    centres_in_box,
    select_object_grasps,
    shrink_box,
)

CLASSES = ("hammer", "pliers", "wrench")


def _dets(boxes, scores, cls) -> ObjectBoxes:
    return ObjectBoxes(np.array(boxes, float), np.array(scores, float), np.array(cls, int), CLASSES)


def _rect(x, y, w=30.0, h=10.0, a=0.0):
    return [x, y, w, h, a]


# two pliers (the second more confident), one hammer
DETS = _dets([[0, 0, 100, 100], [200, 0, 300, 100], [0, 200, 100, 300]], [0.6, 0.9, 0.95], [1, 1, 0])
RECTS = np.array(
    [
        _rect(50, 250),  # 0: on the hammer, best score overall
        _rect(20, 20),  # 1: pliers A, high score, far from its centre
        _rect(52, 48),  # 2: pliers A, near its centre, low score
        _rect(250, 50),  # 3: pliers B, at its centre
        _rect(290, 95),  # 4: pliers B corner: outside the shrunk box
        _rect(150, 150),  # 5: on nothing
    ]
)
SCORES = np.array([0.99, 0.8, 0.3, 0.5, 0.95, 0.9])


def test_highest_score_rule_ranks_instances_by_confidence():
    q = select_object_grasps(DETS, RECTS, SCORES, "pliers", rule="highest_score", shrink=0.1)
    assert q.found
    assert [g.instance.score for g in q.instances] == [0.9, 0.6]
    assert [g.indices.tolist() for g in q.instances] == [[3], [1, 2]]
    rect, score, inst = q.chosen
    np.testing.assert_allclose(rect, RECTS[3])
    assert score == 0.5 and inst.cls == "pliers"
    assert q.scores.tolist() == [0.5, 0.8, 0.3]


def test_nearest_centroid_rule():
    q = select_object_grasps(DETS, RECTS, SCORES, "pliers", rule="nearest_centroid", shrink=0.1)
    assert [g.indices.tolist() for g in q.instances] == [[3], [2, 1]]


def test_plain_box_keeps_the_corner_grasp():
    q = select_object_grasps(DETS, RECTS, SCORES, "pliers", shrink=0.0)
    assert q.instances[0].indices.tolist() == [4, 3]


def test_absent_object_is_not_found_without_grasps():
    q = select_object_grasps(DETS, RECTS, SCORES, "wrench")
    assert not q.found and q.chosen is None
    js = q.to_json()
    assert js["found"] is False and js["grasps"] == [] and js["objects"] == []
    assert "no wrench" in js["message"]


def test_detected_but_no_grasp_on_it():
    q = select_object_grasps(DETS, RECTS[[5]], SCORES[[5]], "hammer")
    assert q.found and q.chosen is None and q.to_json()["grasps"] == []
    assert "no grasp" in q.message


def test_unknown_object_and_bad_arguments():
    with pytest.raises(UnknownObjectError, match="knows hammer, pliers, wrench"):
        select_object_grasps(DETS, RECTS, SCORES, "banana")
    with pytest.raises(ValueError, match="rule"):
        select_object_grasps(DETS, RECTS, SCORES, "hammer", rule="random")
    with pytest.raises(ValueError, match="shrink"):
        select_object_grasps(DETS, RECTS, SCORES, "hammer", shrink=0.6)


def test_grasps_are_tagged_with_their_object():
    js = select_object_grasps(DETS, RECTS, SCORES, "hammer").to_json()
    assert len(js["grasps"]) == 1
    g = js["grasps"][0]
    assert g["object"] == {"class": "hammer", "box": [0.0, 200.0, 100.0, 300.0], "score": 0.95}
    assert g["center"] == [50.0, 250.0] and len(g["corners"]) == 4


def test_overlapping_boxes_give_each_grasp_one_owner():
    dets = _dets([[0, 0, 100, 100], [60, 0, 160, 100]], [0.9, 0.8], [1, 1])
    rects = np.array([_rect(70, 50), _rect(90, 50)])  # inside both; nearer A's / B's centre
    q = select_object_grasps(dets, rects, np.array([0.5, 0.6]), "pliers", shrink=0.0)
    assert [g.indices.tolist() for g in q.instances] == [[0], [1]]


def test_min_detection_drops_weak_instances():
    q = select_object_grasps(DETS, RECTS, SCORES, "pliers", min_detection=0.7)
    assert len(q.instances) == 1


def test_box_helpers():
    np.testing.assert_allclose(shrink_box(np.array([0, 0, 100, 50]), 0.1), [10, 5, 90, 45])
    inside = centres_in_box(np.array([_rect(5, 5), _rect(50, 25)]), np.array([0, 0, 100, 50]), 0.1)
    assert inside.tolist() == [False, True]
