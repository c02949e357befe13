"""Differentiable oriented-rectangle IoU (the paper's Algorithm 1) and the training losses.

The intersection of two convex quadrilaterals is the convex polygon spanned by
the corners of each inside the other and the crossings of their edges (the
Separating-Axis view: no crossing and no contained corner means disjoint).
Candidate points are ordered by angle about their centroid (the ordering is not
differentiated; the coordinates are) and the shoelace formula gives the area.
Masked-out branches use safe denominators so gradients stay finite for
identical, disjoint, nested, touching and zero-area rectangles.
"""

from __future__ import annotations

import math

import numpy as np
import torch
import torch.nn.functional as F

from grasp.evaluation.metrics import correct

_EPS = 1e-9


def wrap_angle(theta: torch.Tensor) -> torch.Tensor:
    """Wrap angles to [-pi/2, pi/2) (theta and theta + pi are the same grasp)."""
    wrapped = torch.remainder(theta + math.pi / 2, math.pi) - math.pi / 2
    # remainder(-tiny, pi) rounds to pi, which would give +pi/2 for angles just below -pi/2.
    return torch.where(wrapped >= math.pi / 2, wrapped - math.pi, wrapped)


def to_corners(rects: torch.Tensor) -> torch.Tensor:
    """Rectangles (N, 5) -> corners (N, 4, 2) in Cornell order (as ``grasp.geometry.to_corners``)."""
    cx, cy, w, h, t = rects.unbind(-1)
    c, s = torch.cos(t), torch.sin(t)
    u = torch.stack([c, -s], -1) * (w / 2)[..., None]
    v = torch.stack([-s, -c], -1) * (h / 2)[..., None]
    centre = torch.stack([cx, cy], -1)
    return torch.stack([centre - u - v, centre + u - v, centre + u + v, centre - u + v], -2)


def _inside(points: torch.Tensor, quad: torch.Tensor, tol: torch.Tensor) -> torch.Tensor:
    edges = torch.roll(quad, -1, dims=1) - quad
    rel = points[:, :, None, :] - quad[:, None, :, :]
    cross = edges[:, None, :, 0] * rel[..., 1] - edges[:, None, :, 1] * rel[..., 0]
    t = tol[:, None, None]
    return (cross >= -t).all(2) | (cross <= t).all(2)


def _crossings(a: torch.Tensor, b: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    da = (torch.roll(a, -1, dims=1) - a)[:, :, None, :]
    db = (torch.roll(b, -1, dims=1) - b)[:, None, :, :]
    diff = b[:, None, :, :] - a[:, :, None, :]
    den = da[..., 0] * db[..., 1] - da[..., 1] * db[..., 0]
    scale = da.abs().sum(-1) * db.abs().sum(-1)
    parallel = den.abs() <= 1e-10 * scale + 1e-30
    safe = torch.where(parallel, torch.ones_like(den), den)
    t = (diff[..., 0] * db[..., 1] - diff[..., 1] * db[..., 0]) / safe
    s = (diff[..., 0] * da[..., 1] - diff[..., 1] * da[..., 0]) / safe
    eps = 1e-9
    valid = ~parallel & (t >= -eps) & (t <= 1 + eps) & (s >= -eps) & (s <= 1 + eps)
    pts = a[:, :, None, :] + t[..., None] * da
    n = a.shape[0]
    return pts.reshape(n, 16, 2), valid.reshape(n, 16)


def rect_intersection_area(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Intersection areas (N,) of rectangle pairs a (N, 5), b (N, 5)."""
    ca, cb = to_corners(a), to_corners(b)
    size = torch.maximum(a[:, 2:4].abs().amax(1), b[:, 2:4].abs().amax(1)).detach()
    tol = 1e-9 * size.clamp_min(1e-12) ** 2
    xs, xs_ok = _crossings(ca, cb)
    pts = torch.cat([ca, cb, xs], 1)
    ok = torch.cat([_inside(ca, cb, tol), _inside(cb, ca, tol), xs_ok], 1)
    count = ok.sum(1)
    okf = ok.to(pts.dtype)[..., None]
    centre = (pts * okf).sum(1) / count.clamp_min(1)[:, None].to(pts.dtype)
    rel = (pts - centre[:, None, :]).detach()
    ang = torch.where(ok, torch.atan2(rel[..., 1], rel[..., 0]), torch.full_like(rel[..., 0], 10.0))
    order = torch.argsort(ang, dim=1)
    pts = torch.gather(pts, 1, order[..., None].expand(-1, -1, 2))
    ok_sorted = torch.gather(ok, 1, order)
    last_idx = (count - 1).clamp_min(0)
    last = torch.gather(pts, 1, last_idx[:, None, None].expand(-1, 1, 2))
    pts = torch.where(ok_sorted[..., None], pts, last)
    x, y = pts[..., 0], pts[..., 1]
    area = 0.5 * (x * torch.roll(y, -1, 1) - torch.roll(x, -1, 1) * y).sum(1).abs()
    return torch.where(count >= 3, area, torch.zeros_like(area))


def rect_iou(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Differentiable oriented IoU (N,) of rectangle pairs a (N, 5), b (N, 5), in the dtype of ``a``.

    Computed in float64: in float32 the inside / crossing tests misclassify the
    corners of identical, near-identical and touching rectangles (IoU off by up to 0.5).
    """
    a64, b64 = a.double(), b.double()
    area_a, area_b = (a64[:, 2] * a64[:, 3]).abs(), (b64[:, 2] * b64[:, 3]).abs()
    # Rounding can leave a sliver of "intersection" between zero-area rectangles; cap it at the smaller area.
    inter = torch.minimum(rect_intersection_area(a64, b64), torch.minimum(area_a, area_b))
    union = area_a + area_b - inter
    return (inter / (union + _EPS)).to(a.dtype)


def iou_loss(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Per-pair loss (N,): ``1 - IoU`` plus a normalised centre distance (DIoU-style).

    The distance term keeps a gradient when the rectangles are disjoint, where
    ``1 - IoU`` alone is flat.
    """
    d2 = ((pred[:, :2] - target[:, :2]) ** 2).sum(1)
    diag2 = (target[:, 2] ** 2 + target[:, 3] ** 2).clamp_min(1.0)
    return 1 - rect_iou(pred, target) + d2 / (d2 + diag2)


def pair_losses(pred: torch.Tensor, gt: torch.Tensor, gt_mask: torch.Tensor, kind: str = "iou",
                image_size: float = 224.0) -> torch.Tensor:
    """The loss of every prediction against every ground truth of its image, ``inf`` for padding.

    Args:
        pred (Tensor[B, K, 5]): K predicted rectangles per image.
        gt (Tensor[B, G, 5]): ground-truth rectangles, padded.
        gt_mask (Tensor[B, G] bool): which of ``gt`` are real.
        kind: ``iou`` (the paper's) or ``mse`` (on normalised x, y, w, h and cos/sin of 2 theta).

    Returns:
        Tensor[B, K, G].
    """
    b, k, _ = pred.shape
    g = gt.shape[1]
    p = pred[:, :, None, :].expand(b, k, g, 5).reshape(-1, 5)
    t = gt[:, None, :, :].expand(b, k, g, 5).reshape(-1, 5)
    if kind == "iou":
        loss = iou_loss(p, t)
    elif kind == "mse":
        loss = F.mse_loss(_mse_code(p, image_size), _mse_code(t, image_size), reduction="none").sum(1)
    else:
        raise ValueError(f"unknown loss {kind!r}")
    return loss.reshape(b, k, g).masked_fill(~gt_mask[:, None, :], float("inf"))


def best_match_loss(pred: torch.Tensor, gt: torch.Tensor, gt_mask: torch.Tensor, kind: str = "iou",
                    image_size: float = 224.0) -> torch.Tensor:
    """Mean over the batch of each prediction's loss against its best-matching ground truth.

    ``pred`` (Tensor[B, 5]) holds one rectangle per image; the rest as :func:`pair_losses`.
    """
    return pair_losses(pred[:, None, :], gt, gt_mask, kind, image_size).amin((1, 2)).mean()


def hypothesis_loss(pred: torch.Tensor, logits: torch.Tensor, gt: torch.Tensor, gt_mask: torch.Tensor,
                    kind: str = "mse", image_size: float = 224.0, epsilon: float = 0.05,
                    confidence_weight: float = 1.0) -> dict[str, torch.Tensor]:
    """Relaxed winner-takes-all loss over K hypotheses (Rupprecht et al. 2017), and their confidences.

    In each image the hypothesis-label pair with the smallest :func:`pair_losses` wins: the winner is
    regressed onto that label with weight ``1 - epsilon``, every other hypothesis onto its own nearest
    label with ``epsilon / (K - 1)`` (so none stops learning).  No hypothesis is pulled toward a point
    between labels.  With K = 1 the regression is :func:`best_match_loss`.  The confidence logits learn,
    by binary cross-entropy, whether their rectangle meets the rectangle metric
    (``grasp.evaluation.metrics.correct``) for some label.

    Args:
        pred (Tensor[B, K, 5]), logits (Tensor[B, K]): the hypotheses and their confidence logits.
        gt, gt_mask, kind, image_size: as :func:`pair_losses`.

    Returns:
        scalars ``reg``, ``conf`` (0 when K = 1) and ``total``.
    """
    b, k, _ = pred.shape
    nearest = pair_losses(pred, gt, gt_mask, kind, image_size).amin(2)  # (B, K): each one's best label
    if k == 1:
        reg = nearest[:, 0].mean()
        return {"reg": reg, "conf": reg * 0, "total": reg}
    winner = F.one_hot(nearest.argmin(1), k).to(pred.dtype)
    weights = winner * (1 - epsilon) + (1 - winner) * (epsilon / (k - 1))
    reg = (weights * nearest).sum(1).mean()
    hits = torch.from_numpy(_meets_metric(pred.detach(), gt, gt_mask)).to(logits)
    conf = F.binary_cross_entropy_with_logits(logits, hits)
    return {"reg": reg, "conf": confidence_weight * conf, "total": reg + confidence_weight * conf}


def _meets_metric(pred: torch.Tensor, gt: torch.Tensor, gt_mask: torch.Tensor) -> np.ndarray:
    """Whether each hypothesis (B, K, 5) is correct by the rectangle metric against its image's labels: (B, K)."""
    p, g, m = pred.cpu().double().numpy(), gt.detach().cpu().double().numpy(), gt_mask.cpu().numpy()
    return np.stack([correct(p[i], g[i][m[i]]) for i in range(len(p))]).astype(np.float32)


def _mse_code(r: torch.Tensor, size: float) -> torch.Tensor:
    return torch.stack([r[:, 0] / size, r[:, 1] / size, r[:, 2] / size, r[:, 3] / size,
                        torch.cos(2 * r[:, 4]), torch.sin(2 * r[:, 4])], 1)
