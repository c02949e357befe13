"""Detection metrics: average precision per class and mAP at an IoU threshold (numpy).

AP is the area under the precision-recall curve with all-point interpolation
(PASCAL VOC 2010+ / COCO style without the 101-point sampling): detections of
a class over all images are sorted by score, each is a true positive when it
matches an unmatched ground-truth box of its class with IoU >= the threshold
(greedy, best IoU first), and precision is made monotone before integrating.
Classes without ground truth are left out of the mean (their AP is NaN).

:func:`no_false_found_threshold` is the rule that sets a detector's confidence
threshold for object requests: the lowest on a grid above every score a
detection of a requested class got on validation frames without that class;
:func:`per_class_thresholds` applies it to each requested class alone.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from grasp.objdet_post import box_iou

Prediction = tuple[np.ndarray, np.ndarray, np.ndarray]  # boxes (N, 4), scores (N,), class ids (N,)
GroundTruth = tuple[np.ndarray, np.ndarray]  # boxes (M, 4), class ids (M,)
THRESHOLD_STEP = 0.01


def no_false_found_threshold(absent_scores: Sequence[float], step: float = THRESHOLD_STEP) -> float:
    """The lowest threshold on a ``step`` grid strictly above every absent-class score: with it no request for
    a class that is not in the frame is answered "found" (one score per such request: its class's best)."""
    if not step > 0:
        raise ValueError(f"step must be positive, got {step}")
    top = max(absent_scores, default=0.0)
    return round((math.floor(top / step + 1e-9) + 1) * step, 6)


def per_class_thresholds(absent_scores: Mapping[str, Sequence[float]], classes: Sequence[str], fallback: float,
                         step: float = THRESHOLD_STEP) -> dict[str, float]:
    """The no-false-found rule per requested class: for class C the lowest threshold on the grid above every
    score C got on a request for C when C was absent (``absent_scores[C]``); ``fallback`` (the global
    threshold) for a class with no such request."""
    return {c: no_false_found_threshold(absent_scores[c], step) if absent_scores.get(c) else fallback
            for c in classes}


def average_precision(recall: np.ndarray, precision: np.ndarray) -> float:
    """All-point interpolated AP from a recall (K,) / precision (K,) curve in score order."""
    r = np.concatenate([[0.0], recall, [1.0]])
    p = np.concatenate([[1.0 if recall.size else 0.0], precision, [0.0]])
    p = np.maximum.accumulate(p[::-1])[::-1]
    steps = np.nonzero(r[1:] != r[:-1])[0]
    return float(np.sum((r[steps + 1] - r[steps]) * p[steps + 1]))


def class_ap(preds: Sequence[Prediction], gts: Sequence[GroundTruth], cls: int, iou_threshold: float) -> float:
    """AP of class ``cls`` over images (NaN when it has no ground truth)."""
    n_gt = sum(int(np.sum(np.asarray(g[1]) == cls)) for g in gts)
    if n_gt == 0:
        return float("nan")
    records = []  # (score, is_tp)
    for (pb, ps, pc), (gb, gc) in zip(preds, gts, strict=True):
        pm = np.asarray(pc) == cls
        gm = np.asarray(gc) == cls
        boxes, scores = np.asarray(pb).reshape(-1, 4)[pm], np.asarray(ps)[pm]
        gboxes = np.asarray(gb).reshape(-1, 4)[gm]
        order = np.argsort(-scores, kind="stable")
        used = np.zeros(len(gboxes), dtype=bool)
        ious = box_iou(boxes[order], gboxes) if len(gboxes) else np.zeros((len(order), 0))
        for k, i in enumerate(order):
            tp = False
            if ious.shape[1]:
                cand = np.where(used, -1.0, ious[k])
                j = int(np.argmax(cand))
                if cand[j] >= iou_threshold:
                    used[j] = tp = True
            records.append((float(scores[i]), tp))
    if not records:
        return 0.0
    records.sort(key=lambda t: -t[0])
    tp = np.cumsum([t[1] for t in records])
    fp = np.cumsum([not t[1] for t in records])
    return average_precision(tp / n_gt, tp / np.maximum(tp + fp, 1))


def mean_average_precision(
    preds: Sequence[Prediction], gts: Sequence[GroundTruth], num_classes: int, iou_threshold: float = 0.5
) -> dict:
    """{"map": mean AP over classes with ground truth, "ap": [AP per class]} at ``iou_threshold``."""
    if len(preds) != len(gts):
        raise ValueError(f"{len(preds)} predictions for {len(gts)} images")
    aps = [class_ap(preds, gts, c, iou_threshold) for c in range(num_classes)]
    valid = [a for a in aps if not np.isnan(a)]
    return {"map": float(np.mean(valid)) if valid else float("nan"), "ap": aps, "iou_threshold": iou_threshold}
