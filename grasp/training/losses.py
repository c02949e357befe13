"""The multi-grasp loss (paper §3.3) over label and offset maps."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
import torch.nn.functional as F

from grasp.losses import iou_loss, rect_iou, wrap_angle
from grasp.training.targets import BACKGROUND, NEGATIVE, POSITIVE

SMOOTH_L1_BETA = 0.1  # offsets' units (patches, log-sizes, radians): quadratic only for small errors


@dataclass
class MultiGraspLossConfig:
    """Weights of the classification terms (labels +1, -1, 0; the paper's 1, 1, 2) and regression."""

    w_positive: float = 1.0
    w_negative: float = 1.0
    w_background: float = 2.0
    w_offsets: float = 1.0
    w_iou: float = 1.0
    score_target: str = "binary"  # binary: +1 anchors aim at 1 | iou: at the IoU of their decoded rectangle

    def to_dict(self) -> dict:
        return asdict(self)


def multigrasp_loss(logits: torch.Tensor, offsets: torch.Tensor, labels: torch.Tensor, target: torch.Tensor,
                    decoded: torch.Tensor, target_rects: torch.Tensor,
                    cfg: MultiGraspLossConfig) -> dict[str, torch.Tensor]:
    """Loss terms (scalars) for one batch.

    Args:
        logits (Tensor[B, NA, G, G]): score logits.
        offsets (Tensor[B, NA, 5, G, G]): predicted offsets.
        labels (Tensor[B, NA, G, G]): +1 / -1 / 0.
        target (Tensor[B, NA, 5, G, G]): offsets of the +1 anchors.
        decoded, target_rects (Tensor[B, NA, 5, G, G]): predicted and true rectangles.

    Each classification term is a mean over the anchors of its label, so the
    few positives are not drowned by the many background anchors.  The
    regression is smooth-L1 on the offsets (a gradient everywhere) plus the
    oriented-IoU loss on the decoded rectangles of the positive anchors (what
    the metric measures).
    """
    pos = labels == POSITIVE
    target_score = pos.float()
    if cfg.score_target == "iou" and pos.any():
        # IoU-aware score (as VarifocalNet): a positive anchor's score aims at how well it localises
        with torch.no_grad():
            iou = rect_iou(decoded.permute(0, 1, 3, 4, 2)[pos], target_rects.permute(0, 1, 3, 4, 2)[pos])
        target_score = target_score.masked_scatter(pos, iou.clamp(0, 1).float())
    elif cfg.score_target not in ("binary", "iou"):
        raise ValueError(f"unknown score_target {cfg.score_target!r}; choose 'binary' or 'iou'")
    bce = F.binary_cross_entropy_with_logits(logits, target_score, reduction="none")

    def masked_mean(x: torch.Tensor, m: torch.Tensor) -> torch.Tensor:
        return (x * m).sum() / m.sum().clamp_min(1)

    terms = {
        "cls_pos": cfg.w_positive * masked_mean(bce, pos.float()),
        "cls_neg": cfg.w_negative * masked_mean(bce, (labels == NEGATIVE).float()),
        "cls_bg": cfg.w_background * masked_mean(bce, (labels == BACKGROUND).float()),
    }
    if pos.any():
        p = offsets.permute(0, 1, 3, 4, 2)[pos]
        t = target.permute(0, 1, 3, 4, 2)[pos]
        diff = torch.cat([p[:, :4] - t[:, :4], wrap_angle(p[:, 4:] - t[:, 4:])], 1)
        terms["reg"] = cfg.w_offsets * F.smooth_l1_loss(diff, torch.zeros_like(diff), beta=SMOOTH_L1_BETA)
        d = decoded.permute(0, 1, 3, 4, 2)[pos]
        r = target_rects.permute(0, 1, 3, 4, 2)[pos]
        terms["iou"] = cfg.w_iou * iou_loss(d, r).mean()
    else:
        terms["reg"] = terms["iou"] = offsets.sum() * 0
    terms["total"] = sum(terms.values())
    return terms
