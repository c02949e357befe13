"""The rectangle metric (Jiang et al. 2011; the paper's Table 1) in numpy.

A predicted rectangle is correct when some ground-truth rectangle has an angle
difference below 30 degrees and an overlap above 0.25.  The overlap is the IoU
(default) or Cornell's original ScoreRect variant, intersection over the
*predicted* area.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from grasp.geometry import angle_diff, rect_area, rect_intersection_area, rect_iou

IOU_THRESHOLD = 0.25
ANGLE_THRESHOLD = np.deg2rad(30.0)
OVERLAPS = ("iou", "scorerect")


def correct(pred: np.ndarray, gt: np.ndarray, overlap: str = "iou", iou_threshold: float = IOU_THRESHOLD,
            angle_threshold: float = ANGLE_THRESHOLD) -> np.ndarray:
    """Whether each prediction (K, 5) matches some ground truth (G, 5): bool (K,)."""
    pred = np.asarray(pred, dtype=np.float64).reshape(-1, 5)
    gt = np.asarray(gt, dtype=np.float64).reshape(-1, 5)
    if not len(pred) or not len(gt):
        return np.zeros(len(pred), dtype=bool)
    p = np.repeat(pred, len(gt), axis=0)
    g = np.tile(gt, (len(pred), 1))
    if overlap == "iou":
        ov = rect_iou(p, g)
    elif overlap == "scorerect":
        area = rect_area(p)
        ov = np.where(area > 0, rect_intersection_area(p, g) / np.where(area > 0, area, 1), 0.0)
    else:
        raise ValueError(f"unknown overlap {overlap!r}; choose from {OVERLAPS}")
    ok = (ov > iou_threshold) & (angle_diff(p[:, 4], g[:, 4]) < angle_threshold)
    return ok.reshape(len(pred), len(gt)).any(axis=1)


def topk_accuracy(preds: Sequence[np.ndarray], gts: Sequence[np.ndarray], ks: Sequence[int] = (1, 5),
                  overlap: str = "iou") -> dict[str, float]:
    """Fraction of images whose first k ranked predictions hold a correct one, per k.

    Args:
        preds: per image, ranked predictions (K_i, 5), best first.
        gts: per image, ground-truth rectangles (G_i, 5).
    """
    if len(preds) != len(gts):
        raise ValueError(f"{len(preds)} prediction lists for {len(gts)} images")
    if not preds:
        raise ValueError("no images to score")
    hits = {k: 0 for k in ks}
    for p, g in zip(preds, gts, strict=True):
        ok = correct(np.asarray(p)[: max(ks)], g, overlap)
        for k in ks:
            hits[k] += bool(ok[:k].any())
    return {f"top{k}": hits[k] / len(preds) for k in ks}


def size_ratio(preds: Sequence[np.ndarray], gts: Sequence[np.ndarray]) -> dict[str, float]:
    """Median w and h of each image's top-1 prediction over those of its nearest-centre ground truth.

    Below 1: the net predicts rectangles smaller than the labels (a bias the rectangle metric punishes).
    """
    ratios = []
    for p, g in zip(preds, gts, strict=True):
        p, g = np.asarray(p, dtype=np.float64).reshape(-1, 5), np.asarray(g, dtype=np.float64).reshape(-1, 5)
        if not len(p) or not len(g):
            continue
        near = g[np.argmin(((g[:, :2] - p[0, :2]) ** 2).sum(1))]
        ratios.append(p[0, 2:4] / np.maximum(near[2:4], 1e-9))
    if not ratios:
        raise ValueError("no image has both a prediction and a ground truth")
    med = np.median(np.array(ratios), axis=0)
    return {"w_ratio": float(med[0]), "h_ratio": float(med[1])}
