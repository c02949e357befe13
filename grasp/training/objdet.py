"""Training loop of the tool detector (:mod:`grasp.models.objdet`) on simulated tool scenes.

Targets per stride-8 cell: a centre heatmap (a Gaussian per box, peak 1 at the
box centre, sigma = box size / 6, CenterNet's penalty-reduced focal loss on
the objectness); positive cells (heatmap >= :data:`POSITIVE_HEAT` and inside
the box, the smallest box where they overlap, the centre cell always) learn
the class (cross-entropy) and the box (GIoU loss, weighted by the heatmap).
Augmentation: flips, 90-degree rotations (a top-down view has no preferred
orientation), brightness / contrast / colour jitter.  AdamW, cosine decay,
seeded; the checkpoint (state dict + config + class names + held-out mAP) is
written every epoch.

``python -m grasp.training.objdet --data runs/objdet/data --out runs/objdet``
"""

from __future__ import annotations

import argparse
import json
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn
from tqdm import tqdm

from grasp.data.tool_scenes import ToolDataset, split_classes
from grasp.evaluation.detection import mean_average_precision
from grasp.models.objdet import ObjDet, ObjDetConfig, load_objdet, save_objdet
from grasp.objdet_post import decode_grasp_layout

POSITIVE_HEAT = 0.5
SIGMA_FRACTION = 1 / 6
MIN_SIGMA = 0.5  # cells
FOCAL_ALPHA, FOCAL_BETA = 2.0, 4.0
BOX_WEIGHT, CLS_WEIGHT = 2.0, 1.0
BRIGHTNESS, CONTRAST, COLOUR = 25.0, 0.2, 0.08
EVAL_CONF = 0.01


@dataclass
class ObjDetTrainConfig:
    """Settings of a detector training run (recorded in the checkpoint)."""

    data: str = "runs/objdet/data"  # dataset roots, comma-separated: every root's train and heldout splits are used
    out: str = "runs/objdet"
    epochs: int = 40  # objdet v4 and v5 (recipes/objdet.yaml's parent): 40, cut short by time_limit_s
    batch_size: int = 16
    lr: float = 3e-3
    weight_decay: float = 5e-4
    warmup_steps: int = 50
    seed: int = 0
    threads: int = 1
    max_train: int = 0  # 0: all scenes
    max_eval: int = 0
    time_limit_s: float = 0.0  # wall-clock budget: the LR schedule follows elapsed time and stops at it; 0: none
    init: str = ""  # a detector checkpoint to fine-tune from (same classes and input size); "": from scratch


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
    roots: list[Path], split: str, limit: int = 0
) -> tuple[np.ndarray, list[np.ndarray], list[np.ndarray], list[str]]:
    """:func:`load_split` of ``split`` under every root, concatenated (``limit`` per root); the class lists
    must agree."""
    parts = [load_split(r / split, limit) for r in roots]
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
) -> tuple[torch.Tensor, dict[str, float]]:
    """Total loss and its parts for raw maps (N, 5 + C, h, w) and targets (N, K[, 4])."""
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
    return total, {"obj": float(l_obj.detach()), "box": float(l_box.detach()), "cls": float(l_cls.detach())}


@torch.no_grad()
def evaluate_map(model: ObjDet, images: np.ndarray, boxes: list, labels: list, batch: int = 32) -> dict:
    """mAP@0.5 (and per class AP) of ``model`` on images (N, S, S, 3) with ground truth boxes / labels."""
    model.eval()
    preds = []
    for i in range(0, len(images), batch):
        x = torch.from_numpy(images[i : i + batch].astype(np.float32)).permute(0, 3, 1, 2)
        b, s = model.predict(x)
        for bb, ss in zip(b.numpy(), s.numpy(), strict=True):
            d = decode_grasp_layout(bb, ss, conf=EVAL_CONF)
            preds.append((d.boxes, d.scores, d.class_ids))
    gts = list(zip(boxes, labels, strict=True))
    return mean_average_precision(preds, gts, model.config.num_classes, iou_threshold=0.5)


def _mean_of_known(values: list[float]) -> float:
    """The mean of the values that are not NaN (a class without ground truth in a set), NaN if none is."""
    known = [v for v in values if not math.isnan(v)]
    return float(np.mean(known)) if known else float("nan")


def initial_model(init: str, classes: tuple[str, ...], input_size: int) -> ObjDet:
    """A new detector for ``classes`` at ``input_size``, or the checkpoint ``init``'s (which must match them)."""
    if not init:
        return ObjDet(ObjDetConfig(classes=classes, input_size=input_size))
    model, _ = load_objdet(init)
    got = (model.config.classes, model.config.input_size)
    if got != (classes, input_size):
        raise ValueError(f"{init}: classes and input size {got} differ from the data's {(classes, input_size)}")
    return model.train()


def train_objdet(cfg: ObjDetTrainConfig, progress: bool = True) -> dict:
    """Train on every ``cfg.data`` root's ``train``, evaluate mAP@0.5 on their ``heldout`` each epoch (pooled;
    per root as ``map50_by_data``); returns the summary."""
    torch.manual_seed(cfg.seed)
    torch.set_num_threads(cfg.threads)
    rng = np.random.default_rng(cfg.seed)
    roots, out = [Path(r) for r in cfg.data.split(",") if r], Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    images, boxes, labels, classes = load_splits(roots, "train", cfg.max_train)
    ev_sets = {str(r): load_split(r / "heldout", cfg.max_eval) for r in roots}
    for r, (*_, ev_classes) in ev_sets.items():
        if ev_classes != classes:
            raise ValueError(f"held-out classes {ev_classes} of {r} differ from training classes {classes}")
    size = images.shape[1]
    model = initial_model(cfg.init, tuple(classes), size)
    mcfg = model.config
    grid = size // mcfg.stride
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    steps_per_epoch = math.ceil(len(images) / cfg.batch_size)
    total = steps_per_epoch * cfg.epochs

    def progress_at(step: int) -> float:
        """Fraction of the run done: by steps, or by wall-clock time under a time limit (whichever is ahead)."""
        done = step / total
        if cfg.time_limit_s:
            done = max(done, (time.time() - t0) / cfg.time_limit_s)
        return min(done, 1.0)

    def lr_at(step: int) -> float:
        if step < cfg.warmup_steps:
            return cfg.lr * (step + 1) / cfg.warmup_steps
        return cfg.lr * 0.5 * (1 + math.cos(math.pi * progress_at(step)))

    t0, step, history = time.time(), 0, []
    best = -1.0
    for epoch in range(cfg.epochs):
        model.train()
        order = rng.permutation(len(images))
        bar = tqdm(range(steps_per_epoch), desc=f"objdet epoch {epoch + 1}/{cfg.epochs}", disable=not progress)
        sums: dict[str, float] = {}
        done = 0
        for k in bar:
            if progress_at(step) >= 1.0:
                break
            idx = order[k * cfg.batch_size : (k + 1) * cfg.batch_size]
            xs, targets = [], []
            for i in idx:
                x, b = augment(images[i], boxes[i], rng)
                xs.append(x)
                targets.append(build_objdet_targets(b, labels[i], grid, mcfg.stride))
            x = torch.from_numpy(np.stack(xs)).permute(0, 3, 1, 2).contiguous()
            heat, weight, cls, tbox = (torch.from_numpy(np.stack(t)) for t in zip(*targets, strict=True))
            for g in opt.param_groups:
                g["lr"] = lr_at(step)
            loss, parts = detection_loss(model, model(x), heat, weight, cls, tbox)
            opt.zero_grad()
            loss.backward()
            nn.utils.clip_grad_norm_(model.parameters(), 10.0)
            opt.step()
            step += 1
            done += 1
            for key, v in parts.items():
                sums[key] = sums.get(key, 0.0) + v
            bar.set_postfix(loss=f"{float(loss.detach()):.3f}")
        evs = {r: evaluate_map(model, *ev_set[:3]) for r, ev_set in ev_sets.items()}
        ev = {
            "map": _mean_of_known([e["map"] for e in evs.values()]),
            "ap": [_mean_of_known(aps) for aps in zip(*(e["ap"] for e in evs.values()), strict=True)],
        }
        rec = {
            "epoch": epoch + 1,
            "seconds": round(time.time() - t0, 1),
            "steps": step,
            **{f"loss_{key}": v / max(done, 1) for key, v in sums.items()},
            "map50": ev["map"],  # the mean over the data roots
            "ap50": dict(zip(classes, ev["ap"], strict=True)),
            "map50_by_data": {r: e["map"] for r, e in evs.items()},
        }
        history.append(rec)
        with (out / "train.jsonl").open("a") as log:
            log.write(json.dumps(rec) + "\n")
        if progress:
            print(json.dumps(rec))
        extra = {"train_config": asdict(cfg), "history": history}
        save_objdet(out / "last.pt", model, {"map50": ev["map"], "ap50": rec["ap50"]}, extra)
        if ev["map"] > best:
            best = ev["map"]
            save_objdet(out / "best.pt", model, {"map50": ev["map"], "ap50": rec["ap50"]}, extra)
        if progress_at(step) >= 1.0:
            break
    return {
        "best_map50": best,
        "history": history,
        "classes": classes,
        "train_scenes": len(images),
        "heldout_scenes": sum(len(e[0]) for e in ev_sets.values()),
    }


def main(argv: list[str] | None = None) -> None:
    """Command line: every field of :class:`ObjDetTrainConfig` as ``--name``."""
    ap = argparse.ArgumentParser(description="Train the tool detector on simulated tool scenes.")
    for k, v in asdict(ObjDetTrainConfig()).items():
        ap.add_argument(f"--{k.replace('_', '-')}", type=type(v), default=v)
    args = ap.parse_args(argv)
    summary = train_objdet(ObjDetTrainConfig(**vars(args)))
    print(json.dumps({k: v for k, v in summary.items() if k != "history"}, indent=1))


if __name__ == "__main__":
    main()
