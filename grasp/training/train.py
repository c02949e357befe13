"""A training run's settings (:class:`TrainConfig`) and the grasp nets' part of the shared loop
(:mod:`grasp.training.loop`): Cornell / Jacquard data split by object or image, anchors, augmentation, targets,
loss and the rectangle metric every epoch.  ``arch = "objdet"`` trains the tool detector through the same loop
(:mod:`grasp.training.objdet`).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np
import torch
from torch import nn

from grasp.data import open_dataset, split_indices
from grasp.data.augment import AugmentConfig
from grasp.evaluation.predict import TorchPredictor, evaluate_predictor
from grasp.losses import hypothesis_loss
from grasp.models import build_model
from grasp.models.anchors import angle_anchors, kmeans_anchors
from grasp.models.efficientnet_lite import lite0_weights_path
from grasp.training import loop
from grasp.training.dataset import CachedSamples, GraspTrainingSet
from grasp.training.distill import Teacher, TeacherConfig, check_compatible, distill_loss
from grasp.training.losses import MultiGraspLossConfig, multigrasp_loss

log = logging.getLogger("grasp.train")


@dataclass
class TrainConfig:
    """Everything that defines a training run; saved in every checkpoint.

    The defaults are the schedule of the shipped multi-grasp lineage's root, multi-grasp v3 (its checkpoint is
    ``recipes/multigrasp.yaml``'s parent): 3 epochs at 1e-3 after 0.3 of warm-up, anchors at even angles, the first
    5 Lite0 units frozen.  Its trunk and ImageNet weights are the recipe's (``recipes/multigrasp-base.yaml``:
    ``model``, ``backbone_weights``), and so are the fine-tunes that ship (``recipes/*.yaml``).  The detector's
    (``arch = "objdet"``) are :data:`ARCH_DEFAULTS`'s; it reads ``data`` roots of tool scenes (each root's
    ``train`` and ``heldout`` splits) and ignores the grasp nets' fields (split, anchors, losses, augmentation).
    """

    arch: str = "multigrasp"  # multigrasp | singlegrasp | objdet
    data: list[str] = field(default_factory=lambda: ["../shared/data/cornell-crops"])
    data_repeat: list[int] = field(default_factory=list)  # training copies per root per epoch; [] = 1 each
    data_format: str = "cornell"
    split: str = "object"
    val_fraction: float = 0.2
    epochs: int = 3
    batch_size: int = 32
    lr: float = 1e-3
    weight_decay: float = 1e-4
    warmup_epochs: float = 0.3
    warmup_steps: int = 0  # warm-up in steps instead of epochs; 0 = warmup_epochs
    seed: int = 0
    out: str = "runs/multigrasp"
    num_anchors: int = 6
    ignore_radius: int = 0  # multigrasp: patches around a positive whose same anchor gets no class loss
    anchor_design: str = "angles"  # multigrasp: kmeans (size and angle) | angles (median size, even angles)
    model: dict = field(default_factory=dict)  # architecture overrides (config dataclass fields)
    loss: str = "iou"  # singlegrasp: iou | mse
    multi_loss: dict = field(default_factory=lambda: MultiGraspLossConfig().to_dict())
    augment: dict = field(default_factory=lambda: AugmentConfig().to_dict())
    backbone_weights: str | None = None  # a state-dict file, or "imagenet": the Lite0 wheel's weights
    init: str | None = None  # start from this checkpoint's weights (and anchors): fine-tuning
    freeze_layers: int = 5
    threads: int = 0  # torch intra-op threads; 0 = torch's default
    max_steps: int = 0  # stop after this many steps (smoke tests); 0 = no limit
    max_samples: int = 0  # use only the first N samples of each split (smoke tests); 0 = all
    time_limit_s: float = 0.0  # wall-clock budget: the cosine follows elapsed time when ahead, stops at it; 0 = none
    teacher: dict = field(default_factory=dict)  # multigrasp: distil an averaged net (distill.TeacherConfig); {}: none

    @classmethod
    def defaults(cls, arch: str) -> TrainConfig:
        """The settings of ``arch`` before any flag: :data:`ARCH_DEFAULTS` over the class defaults."""
        return cls(arch=arch, **ARCH_DEFAULTS.get(arch, {}))


# where an architecture's defaults differ from the grasp nets': the detector's are objdet v4's schedule (its
# parent lineage: 40 epochs, cut short by time_limit_s in the runs that shipped; docs/HISTORY.md)
ARCH_DEFAULTS: dict[str, dict] = {
    "objdet": {"data": ["runs/objdet/data"], "out": "runs/objdet", "epochs": 40, "batch_size": 16, "lr": 3e-3,
               "weight_decay": 5e-4, "warmup_steps": 50, "threads": 1},
}


def data_repeats(cfg: TrainConfig) -> list[int]:
    """``cfg.data_repeat``, one count >= 1 per data root (1 each when empty)."""
    repeats = cfg.data_repeat or [1] * len(cfg.data)
    if len(repeats) != len(cfg.data) or min(repeats) < 1:
        raise ValueError(f"data_repeat needs one count >= 1 per data root ({len(cfg.data)}), got {repeats}")
    return repeats


def _load_splits(cfg: TrainConfig, size: int) -> tuple[CachedSamples, CachedSamples]:
    """Training and validation samples of every root; a root's training samples repeated ``data_repeat`` times."""
    train_parts, val_parts = [], []
    for root, repeat in zip(cfg.data, data_repeats(cfg), strict=True):
        ds = open_dataset(root, cfg.data_format)
        tr, va = split_indices(ds.group_ids, cfg.split, cfg.val_fraction, cfg.seed)
        if cfg.max_samples:
            tr, va = tr[: cfg.max_samples], va[: cfg.max_samples]
        train = CachedSamples(ds, tr, size)
        train.repeat(repeat)
        train_parts.append(train)
        val_parts.append(CachedSamples(ds, va, size))
    return _merge(train_parts), _merge(val_parts)


def _merge(parts: list[CachedSamples]) -> CachedSamples:
    out = parts[0]
    for p in parts[1:]:
        for name in ("images", "positives", "negatives", "ids"):
            getattr(out, name).extend(getattr(p, name))
    return out


def _anchors(cfg: TrainConfig, rects: np.ndarray) -> list[list[float]]:
    if cfg.anchor_design == "kmeans":
        anchors = kmeans_anchors(rects, cfg.num_anchors, cfg.seed)
    elif cfg.anchor_design == "angles":
        anchors = angle_anchors(rects, cfg.num_anchors)
    else:
        raise ValueError(f"unknown anchor design {cfg.anchor_design!r}; choose 'kmeans' or 'angles'")
    return anchors.round(4).tolist()


def train(cfg: TrainConfig, progress: bool = True) -> dict:
    """Run (or resume) a training run of ``cfg.arch`` through the shared loop; returns the best validation
    metric (``best_top1``, the detector's ``best_map50``) and the number of epochs."""
    if cfg.arch == "objdet":
        from grasp.training.objdet import detector_task

        return loop.run(cfg, detector_task, progress)
    return loop.run(cfg, grasp_task, progress)


def grasp_task(cfg: TrainConfig, resumed: nn.Module | None, device: torch.device) -> loop.Task:
    """A grasp net's part of the loop: Cornell-format data, its anchors, targets, loss and rectangle metric."""
    model_cfg = dict(cfg.model)
    size = int(model_cfg.get("input_size", 224))
    train_set, val_set = _load_splits(cfg, size)
    log.info("data: %d training / %d validation images (%s split)", len(train_set), len(val_set), cfg.split)
    if resumed is not None:
        model = resumed
    elif cfg.init:
        model = loop.init_model(cfg)
    else:
        if cfg.arch == "multigrasp":
            model_cfg["anchors"] = _anchors(cfg, np.concatenate(train_set.positives))
        model = build_model(cfg.arch, model_cfg)
        if cfg.backbone_weights:
            path = lite0_weights_path() if cfg.backbone_weights == "imagenet" else cfg.backbone_weights
            n = model.load_backbone(path, cfg.freeze_layers)
            log.info("loaded %d backbone tensors from %s; froze the first %d layers", n, path, cfg.freeze_layers)
        else:
            log.info("no --backbone-weights: training the front from scratch")
    anchors = np.asarray(model.config.anchors) if cfg.arch == "multigrasp" else None
    stride = model.config.stride if cfg.arch == "multigrasp" else 1
    data = GraspTrainingSet(train_set, cfg.arch, AugmentConfig(**cfg.augment), cfg.seed, anchors, stride, size,
                            cfg.ignore_radius)
    loss_cfg = MultiGraspLossConfig(**cfg.multi_loss)
    teacher = None
    if cfg.teacher:
        if cfg.arch != "multigrasp":
            raise ValueError(f"--teacher distils a multi-grasp net, not {cfg.arch}")
        teacher_cfg = TeacherConfig(**cfg.teacher)
        teacher = Teacher(teacher_cfg)
        check_compatible(teacher, model)

    def validate(net: nn.Module, on: torch.device) -> dict:
        return evaluate_predictor(TorchPredictor(net, on), val_set.images, val_set.positives)

    def loss(net: nn.Module, m: nn.Module, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        if cfg.arch != "multigrasp":
            return _single_loss(net, m, batch, cfg)
        logits, offsets = net(batch["image"])
        terms = multigrasp_loss(logits, offsets, batch["labels"], batch["offsets"], m.decode(offsets),
                                m.decode(batch["offsets"]), loss_cfg)
        if teacher is not None:
            soft = distill_loss(logits, offsets, *teacher(batch["image"]), teacher_cfg)
            terms = {**terms, **soft, "total": terms["total"] + sum(soft.values())}
        return terms

    return loop.Task(model, data, loss, validate,
                     best_key="top1", curves=("val_top1", "val_top5"), curve_label="rectangle-metric accuracy")


def _single_loss(net, model, batch, cfg: TrainConfig) -> dict[str, torch.Tensor]:
    rects, logits = net(batch["image"])
    mc = model.config
    return hypothesis_loss(rects, logits, batch["gt"], batch["gt_mask"], cfg.loss, float(mc.input_size),
                           mc.wta_epsilon, mc.confidence_weight)
