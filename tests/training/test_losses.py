"""grasp.training.losses: the multi-grasp loss terms, IGNORE labels and the IoU-aware score target."""

from __future__ import annotations

import pytest
import torch

from grasp.losses import rect_iou
from grasp.training.losses import MultiGraspLossConfig, multigrasp_loss
from grasp.training.targets import IGNORE, NEGATIVE, POSITIVE

NA, G = 2, 3


def maps(pred_rect: list[float], true_rect: list[float]):
    """One positive at anchor 0, patch (1, 1); everything else background."""
    labels = torch.zeros(1, NA, G, G, dtype=torch.int8)
    labels[0, 0, 1, 1] = POSITIVE
    decoded = torch.zeros(1, NA, 5, G, G)
    target_rects = torch.zeros(1, NA, 5, G, G)
    decoded[0, 0, :, 1, 1] = torch.tensor(pred_rect)
    target_rects[0, 0, :, 1, 1] = torch.tensor(true_rect)
    return labels, decoded, target_rects


def run(logits, labels, decoded, target_rects, **cfg):
    offsets = torch.zeros(1, NA, 5, G, G, requires_grad=True)
    return multigrasp_loss(logits, offsets, labels, torch.zeros(1, NA, 5, G, G), decoded, target_rects,
                           MultiGraspLossConfig(**cfg))


def test_iou_score_target_is_the_positive_anchors_iou():
    pred, true = [50.0, 50.0, 40.0, 20.0, 0.0], [60.0, 50.0, 40.0, 20.0, 0.0]  # IoU 30 / 50 = 0.6
    labels, decoded, target_rects = maps(pred, true)
    iou = float(rect_iou(torch.tensor([pred]), torch.tensor([true]))[0])
    assert iou == pytest.approx(0.6, abs=1e-6)
    for target, optimum in (("iou", iou), ("binary", 1.0)):
        logits = torch.zeros(1, NA, G, G, requires_grad=True)
        run(logits, labels, decoded, target_rects, score_target=target)["cls_pos"].backward()
        # d BCE / d logit = sigmoid(logit) - target: at logit 0, 0.5 - target
        assert float(logits.grad[0, 0, 1, 1]) == pytest.approx(0.5 - optimum, abs=1e-6)


def test_ignored_anchors_get_no_classification_loss():
    labels, decoded, target_rects = maps([50.0, 50.0, 40.0, 20.0, 0.0], [50.0, 50.0, 40.0, 20.0, 0.0])
    labels[0, 1, 0, 0] = IGNORE
    labels[0, 1, 2, 2] = NEGATIVE
    logits = torch.zeros(1, NA, G, G, requires_grad=True)
    run(logits, labels, decoded, target_rects)["total"].backward()
    assert float(logits.grad[0, 1, 0, 0]) == 0.0
    assert float(logits.grad[0, 1, 2, 2]) > 0 and float(logits.grad[0, 1, 1, 1]) > 0  # negative, background


def test_unknown_score_target_is_refused():
    labels, decoded, target_rects = maps([50.0, 50.0, 40.0, 20.0, 0.0], [50.0, 50.0, 40.0, 20.0, 0.0])
    with pytest.raises(ValueError, match="score_target"):
        run(torch.zeros(1, NA, G, G), labels, decoded, target_rects, score_target="quality")
