"""Training loop of the tool detector (:mod:`grasp.models.objdet`) on simulated tool scenes.

Targets per stride-8 cell: a centre heatmap (a Gaussian per box, peak 1 at the
box centre, sigma = box size / 6, CenterNet's penalty-reduced focal loss on
the objectness); positive cells (heatmap >= :data:`POSITIVE_HEAT` and inside
the box, the smallest box where they overlap, the centre cell always) learn
the class (cross-entropy) and the box (GIoU loss, weighted by the heatmap).
Augmentation: flips, 90-degree rotations (a top-down view has no preferred
orientation), brightness / contrast / colour jitter, seeded per epoch and scene.
Validation: mAP@0.5 on every root's ``heldout`` split.  The schedule, logs and
checkpoints are the shared loop's (:mod:`grasp.training.loop`), as the grasp nets':

``grasp train --model objdet --data runs/objdet/data --out runs/objdet``
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import torch
from torch import nn

from grasp.data.tool_scenes import ToolDataset, split_classes
from grasp.evaluation.detection import mean_average_precision
from grasp.models.objdet import ObjDet, ObjDetConfig
from grasp.objdet_post import decode_grasp_layout
from grasp.training import loop
from grasp.training.dataset import EpochSeeded
from grasp.training.train import TrainConfig, data_repeats

POSITIVE_HEAT = 0.5
SIGMA_FRACTION = 1 / 6
MIN_SIGMA = 0.5  # cells
FOCAL_ALPHA, FOCAL_BETA = 2.0, 4.0
BOX_WEIGHT, CLS_WEIGHT = 2.0, 1.0
BRIGHTNESS, CONTRAST, COLOUR = 25.0, 0.2, 0.08
EVAL_CONF = 0.01


def load_split(root: Path, limit: int = 0) -> tuple[np.ndarray, list[np.ndarray], list[np.ndarray], list[str]]:
    """Images (N, S, S, 3) uint8, boxes per image (M, 4), class ids per image (M,), class names."""
    ds = ToolDataset(root)
    classes = split_classes(root)
    n = len(ds) if not limit else min(limit, len(ds))
    images, boxes, labels = [], [], []
    for i in range(n):
        s = ds[i]
        images.append(s.image)
        boxes.append(s.boxes.astype(np.float32))
        labels.append(np.array([classes.index(c) for c in s.classes], dtype=np.int64))
    return np.stack(images), boxes, labels, classes


def load_splits(
    roots: list[Path], split: str, limit: int = 0, repeats: list[int] | None = None
) -> tuple[np.ndarray, list[np.ndarray], list[np.ndarray], list[str]]:
    """:func:`load_split` of ``split`` under every root, concatenated (``limit`` per root, each root's scenes
    ``repeats`` times over); the class lists must agree."""
    parts = []
    for r, times in zip(roots, repeats or [1] * len(roots), strict=True):
        images, boxes, labels, classes = load_split(r / split, limit)
        parts.append((np.concatenate([images] * times), boxes * times, labels * times, classes))
    classes = parts[0][3]
    for r, part in zip(roots, parts, strict=True):
        if part[3] != classes:
            raise ValueError(f"{r / split} has classes {part[3]}, {roots[0] / split} has {classes}")
    return (
        np.concatenate([p[0] for p in parts]),
        [b for p in parts for b in p[1]],
        [c for p in parts for c in p[2]],
        classes,
    )


def augment(img: np.ndarray, boxes: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Random flips, 90-degree rotation and colour jitter of a square image (S, S, 3) and its boxes (M, 4)."""
    s = img.shape[0]
    b = boxes.copy()
    if rng.random() < 0.5:
        img = img[:, ::-1]
        b[:, [0, 2]] = s - b[:, [2, 0]]
    if rng.random() < 0.5:
        img = img[::-1]
        b[:, [1, 3]] = s - b[:, [3, 1]]
    if rng.random() < 0.5:  # transpose: x <-> y (with the flips, all 8 symmetries of the square)
        img = img.transpose(1, 0, 2)
        b = b[:, [1, 0, 3, 2]]
    x = img.astype(np.float32)
    x = (x - 128) * (1 + rng.uniform(-CONTRAST, CONTRAST)) + 128 + rng.uniform(-BRIGHTNESS, BRIGHTNESS)
    x = x * (1 + rng.uniform(-COLOUR, COLOUR, size=3))
    return np.clip(x, 0, 255).astype(np.float32), b


def build_objdet_targets(
    boxes: np.ndarray, labels: np.ndarray, grid: int, stride: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per cell (grid * grid): heatmap (K,), positive weight (K,) (0 = negative), class (K,), box (K, 4)."""
    heat = np.zeros((grid, grid), np.float32)
    weight = np.zeros((grid, grid), np.float32)
    cls = np.zeros((grid, grid), np.int64)
    tbox = np.zeros((grid, grid, 4), np.float32)
    area_at = np.full((grid, grid), np.inf, np.float32)
    centres = (np.arange(grid) + 0.5) * stride
    cx, cy = np.meshgrid(centres, centres)
    for (x0, y0, x1, y1), c in zip(boxes, labels, strict=True):
        bw, bh = max(x1 - x0, 1.0), max(y1 - y0, 1.0)
        mx, my = (x0 + x1) / 2, (y0 + y1) / 2
        sx = max(bw / stride * SIGMA_FRACTION, MIN_SIGMA) * stride
        sy = max(bh / stride * SIGMA_FRACTION, MIN_SIGMA) * stride
        g = np.exp(-((cx - mx) ** 2) / (2 * sx**2) - ((cy - my) ** 2) / (2 * sy**2))
        ci, cj = min(int(my // stride), grid - 1), min(int(mx // stride), grid - 1)
        g[ci, cj] = 1.0
        heat = np.maximum(heat, g)
        inside = (cx > x0) & (cx < x1) & (cy > y0) & (cy < y1)
        pos = ((g >= POSITIVE_HEAT) & inside) | (g == 1.0)
        take = pos & (bw * bh < area_at)
        area_at[take] = bw * bh
        weight[take] = g[take]
        cls[take] = c
        tbox[take] = (x0, y0, x1, y1)
    return heat.reshape(-1), weight.reshape(-1), cls.reshape(-1), tbox.reshape(-1, 4)


def giou_loss(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """1 - GIoU of boxes (M, 4) xyxy."""
    ix0 = torch.maximum(pred[:, 0], target[:, 0])
    iy0 = torch.maximum(pred[:, 1], target[:, 1])
    ix1 = torch.minimum(pred[:, 2], target[:, 2])
    iy1 = torch.minimum(pred[:, 3], target[:, 3])
    inter = (ix1 - ix0).clamp(min=0) * (iy1 - iy0).clamp(min=0)
    ap = (pred[:, 2] - pred[:, 0]) * (pred[:, 3] - pred[:, 1])
    at = (target[:, 2] - target[:, 0]) * (target[:, 3] - target[:, 1])
    union = ap + at - inter
    iou = inter / union.clamp(min=1e-6)
    ex0 = torch.minimum(pred[:, 0], target[:, 0])
    ey0 = torch.minimum(pred[:, 1], target[:, 1])
    ex1 = torch.maximum(pred[:, 2], target[:, 2])
    ey1 = torch.maximum(pred[:, 3], target[:, 3])
    enclose = ((ex1 - ex0) * (ey1 - ey0)).clamp(min=1e-6)
    return 1 - (iou - (enclose - union) / enclose)


def detection_loss(
    model: ObjDet, raw: torch.Tensor, heat: torch.Tensor, weight: torch.Tensor, cls: torch.Tensor, tbox: torch.Tensor
) -> dict[str, torch.Tensor]:
    """The loss terms (``total``, ``obj``, ``box``, ``cls``) of raw maps (N, 5 + C, h, w) and targets (N, K[, 4])."""
    obj, boxes, logits, _ = model.decode(raw)
    p = torch.sigmoid(obj).clamp(1e-4, 1 - 1e-4)
    is_peak = heat >= 1.0
    pos_term = -((1 - p) ** FOCAL_ALPHA) * torch.log(p) * is_peak
    neg_term = -((1 - heat) ** FOCAL_BETA) * p**FOCAL_ALPHA * torch.log(1 - p) * ~is_peak
    n_obj = is_peak.sum().clamp(min=1)
    l_obj = (pos_term + neg_term).sum() / n_obj
    pos = weight > 0
    if pos.any():
        w = weight[pos]
        l_box = (giou_loss(boxes[pos], tbox[pos]) * w).sum() / w.sum()
        l_cls = (nn.functional.cross_entropy(logits[pos], cls[pos], reduction="none") * w).sum() / w.sum()
    else:
        l_box = l_cls = raw.sum() * 0
    total = l_obj + BOX_WEIGHT * l_box + CLS_WEIGHT * l_cls
    return {"total": total, "obj": l_obj, "box": l_box, "cls": l_cls}


@torch.no_grad()
def evaluate_map(model: ObjDet, images: np.ndarray, boxes: list, labels: list, batch: int = 32,
                 device: torch.device | None = None) -> dict:
    """mAP@0.5 (and per class AP) of ``model`` on images (N, S, S, 3) with ground truth boxes / labels."""
    model.eval()
    preds = []
    for i in range(0, len(images), batch):
        x = torch.from_numpy(images[i : i + batch].astype(np.float32)).permute(0, 3, 1, 2).to(device)
        b, s = model.predict(x)
        for bb, ss in zip(b.cpu().numpy(), s.cpu().numpy(), strict=True):
            d = decode_grasp_layout(bb, ss, conf=EVAL_CONF)
            preds.append((d.boxes, d.scores, d.class_ids))
    gts = list(zip(boxes, labels, strict=True))
    return mean_average_precision(preds, gts, model.config.num_classes, iou_threshold=0.5)


def _mean_of_known(values: list[float]) -> float:
    """The mean of the values that are not NaN (a class without ground truth in a set), NaN if none is."""
    known = [v for v in values if not math.isnan(v)]
    return float(np.mean(known)) if known else float("nan")


def initial_model(cfg: TrainConfig, classes: tuple[str, ...], input_size: int) -> ObjDet:
    """A new detector for ``classes`` at ``input_size``, or the checkpoint ``cfg.init``'s (which must match them)."""
    if not cfg.init:
        return ObjDet(ObjDetConfig(classes=classes, input_size=input_size))
    model = loop.init_model(cfg)
    got = (model.config.classes, model.config.input_size)
    if got != (classes, input_size):
        raise ValueError(f"{cfg.init}: classes and input size {got} differ from the data's {(classes, input_size)}")
    return model


class ToolTrainingSet(EpochSeeded):
    """Augmented tool scenes with their targets; items ``image`` (Tensor[3, S, S] float 0..255), ``heat``,
    ``weight``, ``cls`` (Tensor[K]) and ``tbox`` (Tensor[K, 4])."""

    def __init__(self, images: np.ndarray, boxes: list[np.ndarray], labels: list[np.ndarray], stride: int,
                 seed: int) -> None:
        super().__init__(seed)
        self.images, self.boxes, self.labels, self.stride = images, boxes, labels, stride
        self.grid = images.shape[1] // stride

    def __len__(self) -> int:
        return len(self.images)

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        x, b = augment(self.images[i], self.boxes[i], self.rng(i))
        heat, weight, cls, tbox = build_objdet_targets(b, self.labels[i], self.grid, self.stride)
        return {"image": torch.from_numpy(x).permute(2, 0, 1).contiguous(), "heat": torch.from_numpy(heat),
                "weight": torch.from_numpy(weight), "cls": torch.from_numpy(cls), "tbox": torch.from_numpy(tbox)}


def detector_task(cfg: TrainConfig, resumed: nn.Module | None, device: torch.device) -> loop.Task:
    """The detector's part of the shared loop: every ``cfg.data`` root's ``train`` scenes (``data_repeat`` times
    over), mAP@0.5 on their ``heldout`` each epoch (pooled as ``map50``, per root as ``map50_by_data``)."""
    roots = [Path(r) for r in cfg.data]
    images, boxes, labels, classes = load_splits(roots, "train", cfg.max_samples, data_repeats(cfg))
    ev_sets = {str(r): load_split(r / "heldout", cfg.max_samples) for r in roots}
    for r, (*_, ev_classes) in ev_sets.items():
        if ev_classes != classes:
            raise ValueError(f"held-out classes {ev_classes} of {r} differ from training classes {classes}")
    model = resumed if resumed is not None else initial_model(cfg, tuple(classes), images.shape[1])

    def loss(net: nn.Module, m: nn.Module, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        return detection_loss(m, net(batch["image"]), batch["heat"], batch["weight"], batch["cls"], batch["tbox"])

    def validate(m: nn.Module, on: torch.device) -> dict:
        evs = {r: evaluate_map(m, *ev_set[:3], device=on) for r, ev_set in ev_sets.items()}
        aps = [_mean_of_known(ap) for ap in zip(*(e["ap"] for e in evs.values()), strict=True)]
        return {"map50": _mean_of_known([e["map"] for e in evs.values()]),  # the mean over the data roots
                "ap50": dict(zip(classes, aps, strict=True)),
                "map50_by_data": {r: e["map"] for r, e in evs.items()}}

    summary = {"classes": classes, "train_scenes": len(images),
               "heldout_scenes": sum(len(e[0]) for e in ev_sets.values())}
    return loop.Task(model, ToolTrainingSet(images, boxes, labels, model.config.stride, cfg.seed), loss, validate,
                     best_key="map50", curves=("val_map50",), curve_label="held-out mAP@0.5", summary=summary)


def main(argv: list[str] | None = None) -> None:
    """The old entry point: names the command that replaced it."""
    sys.exit("python -m grasp.training.objdet is gone: the detector trains through the shared loop with "
             "`grasp train --model objdet --data ROOT[ ROOT...] --out RUN` (--max-samples for --max-train/--max-eval)")


if __name__ == "__main__":
    main()
