"""Post-processing shared by ``grasp predict``, evaluation and the service (numpy only).

Every exported network follows one output contract (see ``export/``):

* ``rects``  (Tensor[N, K, 5]): candidate rectangles in network-input pixels;
* ``scores`` (Tensor[N, K]): grasp quality in [0, 1].

The single-grasp net has K = 1; the multi-grasp net has one candidate per
anchor and grid cell.  This module turns one image's candidates into a ranked,
de-duplicated list.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from grasp.geometry import rect_iou, to_corners

# Candidates kept before NMS: bounds the O(K^2) cost of rotated NMS.
DEFAULT_PRE_NMS = 50
DEFAULT_NMS_IOU = 0.3
# Rows of the pairwise IoU computed beyond the grasps still wanted (some candidates get suppressed).
_NMS_SLACK = 3


@dataclass(frozen=True)
class Ranked:
    """Ranked grasps of one image: rects (K, 5) and scores (K,), best first."""

    rects: np.ndarray
    scores: np.ndarray


def rotated_nms(rects: np.ndarray, scores: np.ndarray, iou_threshold: float, max_out: int) -> np.ndarray:
    """Greedy NMS on the oriented IoU; returns indices into ``rects`` (best first).

    Only candidates whose circumscribed circles meet can overlap, so the exact IoU
    is computed for those pairs alone, and for the next few undecided candidates
    at once (one ``rect_iou`` call per chunk instead of one per kept grasp).
    """
    order = np.argsort(-scores, kind="stable")
    r = rects[order]
    n = len(r)
    radius = 0.5 * np.hypot(r[:, 2], r[:, 3])
    later = np.arange(n)
    suppressed = np.zeros(n, dtype=bool)
    keep: list[int] = []
    start = 0
    while start < n and len(keep) < max_out:
        chunk = start + np.flatnonzero(~suppressed[start:])[: max_out - len(keep) + _NMS_SLACK]
        if not chunk.size:
            break
        gap = np.hypot(r[chunk, None, 0] - r[None, :, 0], r[chunk, None, 1] - r[None, :, 1])
        near = (gap < radius[chunk, None] + radius[None, :]) & (later[None, :] > chunk[:, None]) & ~suppressed
        row, col = np.nonzero(near)
        overlaps = np.zeros(near.shape, dtype=bool)
        overlaps[row, col] = rect_iou(r[chunk[row]], r[col]) > iou_threshold
        for k, i in enumerate(chunk):
            if suppressed[i]:
                continue
            keep.append(int(i))
            if len(keep) == max_out:
                break
            suppressed |= overlaps[k]
        start = int(chunk[-1]) + 1
    return order[np.asarray(keep, dtype=np.int64)]


def rank_grasps(
    rects: np.ndarray,
    scores: np.ndarray,
    top_k: int = 5,
    min_score: float = 0.0,
    nms_iou: float = DEFAULT_NMS_IOU,
    pre_nms: int = DEFAULT_PRE_NMS,
) -> Ranked:
    """Threshold, keep the ``pre_nms`` best, rotated NMS, and return at most ``top_k``.

    Args:
        rects (ndarray[K, 5]): candidates of one image.
        scores (ndarray[K]): their scores.
    """
    rects = np.asarray(rects, dtype=np.float64).reshape(-1, 5)
    scores = np.asarray(scores, dtype=np.float64).reshape(-1)
    ok = np.isfinite(scores) & np.all(np.isfinite(rects), axis=1) & (scores >= min_score)
    rects, scores = rects[ok], scores[ok]
    if pre_nms and scores.size > pre_nms:
        top = np.argpartition(-scores, pre_nms - 1)[:pre_nms]
        rects, scores = rects[top], scores[top]
    keep = rotated_nms(rects, scores, nms_iou, max(top_k, 0))
    return Ranked(rects[keep], scores[keep])


def grasps_to_json(rects: np.ndarray, scores: np.ndarray) -> list[dict]:
    """Ranked rects (K, 5) and scores (K,) as the JSON grasp records of the API and CLI."""
    corners = to_corners(rects)
    return [
        {
            "center": [float(r[0]), float(r[1])],
            "width": float(r[2]),
            "height": float(r[3]),
            "angle": float(r[4]),
            "score": float(s),
            "corners": [[float(x), float(y)] for x, y in c],
        }
        for r, s, c in zip(rects, scores, corners, strict=True)
    ]
