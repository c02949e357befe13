"""The training loop for both networks: Adam with weight decay and cosine LR decay, validation
with the rectangle metric every epoch, weights-only checkpoints (last and best), resume,
a JSON-lines log and a PNG of the curves.  Runs data-parallel under ``torchrun`` (gloo on CPU,
nccl on GPUs) and on a GPU when one is present.
"""

from __future__ import annotations

import json
import logging
import math
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
import torch.distributed as dist
from torch.nn.parallel import DistributedDataParallel
from torch.utils.data import DataLoader
from torch.utils.data.distributed import DistributedSampler
from tqdm import tqdm

from grasp.data import open_dataset, split_indices
from grasp.data.augment import AugmentConfig
from grasp.evaluation.predict import TorchPredictor, evaluate_predictor
from grasp.losses import hypothesis_loss
from grasp.models import build_model, load_checkpoint, save_checkpoint
from grasp.models.anchors import angle_anchors, kmeans_anchors
from grasp.models.efficientnet_lite import lite0_weights_path
from grasp.training.dataset import CachedSamples, GraspTrainingSet
from grasp.training.losses import MultiGraspLossConfig, multigrasp_loss

log = logging.getLogger("grasp.train")


@dataclass
class TrainConfig:
    """Everything that defines a training run; saved in every checkpoint.

    The defaults are the schedule of the shipped multi-grasp lineage's root, multi-grasp v3 (its checkpoint is
    ``recipes/multigrasp.yaml``'s parent): 3 epochs at 1e-3 after 0.3 of warm-up, anchors at even angles, the first
    5 Lite0 units frozen.  Its trunk and ImageNet weights are the recipe's (``recipes/multigrasp-base.yaml``:
    ``model``, ``backbone_weights``), and so are the fine-tunes that ship (``recipes/*.yaml``).
    """

    arch: str = "multigrasp"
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


def _distributed() -> tuple[int, int]:
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world > 1 and not dist.is_initialized():
        dist.init_process_group("nccl" if torch.cuda.is_available() else "gloo")
    return (dist.get_rank(), world) if world > 1 else (0, 1)


def _load_splits(cfg: TrainConfig, size: int) -> tuple[CachedSamples, CachedSamples]:
    """Training and validation samples of every root; a root's training samples repeated ``data_repeat`` times."""
    repeats = cfg.data_repeat or [1] * len(cfg.data)
    if len(repeats) != len(cfg.data) or min(repeats) < 1:
        raise ValueError(f"data_repeat needs one count >= 1 per data root ({len(cfg.data)}), got {repeats}")
    train_parts, val_parts = [], []
    for root, repeat in zip(cfg.data, repeats, strict=True):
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


def _lr_factor(step: int, total: int, warmup: int) -> float:
    if step < warmup:
        return (step + 1) / warmup
    return 0.5 * (1 + math.cos(math.pi * (step - warmup) / max(1, total - warmup)))


def train(cfg: TrainConfig) -> dict:
    """Run (or resume) a training run; returns the best validation metrics."""
    rank, world = _distributed()
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed + rank)
    cuda = torch.cuda.is_available()
    device = torch.device("cuda", rank % torch.cuda.device_count()) if cuda else torch.device("cpu")
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    model_cfg = dict(cfg.model)
    size = int(model_cfg.get("input_size", 224))
    train_set, val_set = _load_splits(cfg, size)
    if rank == 0:
        log.info("data: %d training / %d validation images (%s split)", len(train_set), len(val_set), cfg.split)

    resume = out / "last.pt"
    start_epoch, best, history, opt_state = 0, -1.0, [], None
    if resume.exists():
        model, ckpt = load_checkpoint(resume)
        if ckpt["train_config"] != asdict(cfg):
            log.warning("resuming %s whose saved config differs from the given one; using the saved model", resume)
        start_epoch, best, history = ckpt["epoch"] + 1, ckpt["best"], ckpt["history"]
        opt_state = ckpt["optimizer"]
        if rank == 0:
            log.info("resumed from %s at epoch %d", resume, start_epoch)
    elif cfg.init:
        model, init_ckpt = load_checkpoint(cfg.init)
        if init_ckpt["arch"] != cfg.arch:
            raise ValueError(f"--init {cfg.init} is a {init_ckpt['arch']} checkpoint, not {cfg.arch}")
        log.info("initialised from %s (its architecture and anchors)", cfg.init)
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
    model.to(device)
    net = DistributedDataParallel(model) if world > 1 else model
    anchors = np.asarray(model.config.anchors) if cfg.arch == "multigrasp" else None
    stride = model.config.stride if cfg.arch == "multigrasp" else 1
    data = GraspTrainingSet(train_set, cfg.arch, AugmentConfig(**cfg.augment), cfg.seed, anchors, stride, size,
                            cfg.ignore_radius)
    sampler = DistributedSampler(data, world, rank, seed=cfg.seed) if world > 1 else None
    loader = DataLoader(data, cfg.batch_size, shuffle=sampler is None, sampler=sampler, drop_last=True,
                        generator=torch.Generator().manual_seed(cfg.seed))
    params = [p for p in model.parameters() if p.requires_grad]
    opt = torch.optim.AdamW(params, lr=cfg.lr, weight_decay=cfg.weight_decay)
    if opt_state:
        opt.load_state_dict(opt_state)
    steps_per_epoch = max(1, len(loader))
    total_steps = cfg.epochs * steps_per_epoch
    warmup = int(cfg.warmup_epochs * steps_per_epoch)
    loss_cfg = MultiGraspLossConfig(**cfg.multi_loss)
    step = start_epoch * steps_per_epoch

    for epoch in range(start_epoch, cfg.epochs):
        data.set_epoch(epoch)
        if sampler:
            sampler.set_epoch(epoch)
        net.train()
        t0, sums, n = time.perf_counter(), {}, 0
        bar = tqdm(loader, desc=f"epoch {epoch + 1}/{cfg.epochs}", disable=rank != 0, leave=False)
        for batch in bar:
            for g in opt.param_groups:
                g["lr"] = cfg.lr * _lr_factor(step, total_steps, warmup)
            batch = {k: v.to(device) for k, v in batch.items()}
            terms = _loss(net, model, batch, cfg, loss_cfg)
            opt.zero_grad(set_to_none=True)
            terms["total"].backward()
            torch.nn.utils.clip_grad_norm_(params, 10.0)
            opt.step()
            step, n = step + 1, n + 1
            for k, v in terms.items():
                sums[k] = sums.get(k, 0.0) + float(v.detach())
            bar.set_postfix(loss=f"{sums['total'] / n:.3f}")
            if cfg.max_steps and step >= cfg.max_steps:
                break
        if rank == 0:
            train_s = time.perf_counter() - t0
            metrics = evaluate_predictor(TorchPredictor(model, device), val_set.images, val_set.positives)
            row = {"epoch": epoch + 1, "step": step, "lr": opt.param_groups[0]["lr"], "train_s": round(train_s, 1),
                   **{f"loss_{k}": v / max(n, 1) for k, v in sums.items()},
                   **{f"val_{k}": v for k, v in metrics.items()}}
            history.append(row)
            log.info("epoch %d: loss %.4f val top1 %.3f top5 %.3f (%.0f s)", epoch + 1, row["loss_total"],
                     metrics["top1"], metrics["top5"], train_s)
            with open(out / "log.jsonl", "a") as f:
                f.write(json.dumps(row) + "\n")
            extra = {"train_config": asdict(cfg), "epoch": epoch, "history": history, "metrics": metrics}
            if metrics["top1"] > best:
                best = metrics["top1"]
                save_checkpoint(out / "best.pt", model, **extra, best=best, optimizer={})
            save_checkpoint(out / "last.pt", model, **extra, best=best, optimizer=opt.state_dict())
            plot_history(history, out / "curves.png")
        if world > 1:
            dist.barrier()
        if cfg.max_steps and step >= cfg.max_steps:
            break
    if world > 1:
        dist.destroy_process_group()
    return {"best_top1": best, "epochs": len(history)}


def _loss(net, model, batch, cfg: TrainConfig, loss_cfg: MultiGraspLossConfig) -> dict[str, torch.Tensor]:
    if cfg.arch == "multigrasp":
        logits, offsets = net(batch["image"])
        decoded = model.decode(offsets)
        target_rects = model.decode(batch["offsets"])
        return multigrasp_loss(logits, offsets, batch["labels"], batch["offsets"], decoded, target_rects, loss_cfg)
    rects, logits = net(batch["image"])
    mc = model.config
    return hypothesis_loss(rects, logits, batch["gt"], batch["gt_mask"], cfg.loss, float(mc.input_size),
                           mc.wta_epsilon, mc.confidence_weight)


def plot_history(history: list[dict], path: Path) -> None:
    """Loss and validation accuracy against epoch, as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ep = [h["epoch"] for h in history]
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4))
    a.plot(ep, [h["loss_total"] for h in history], label="train loss")
    a.set_xlabel("epoch")
    a.set_ylabel("loss")
    a.legend()
    for k in ("val_top1", "val_top5"):
        b.plot(ep, [h[k] for h in history], label=k)
    b.set_xlabel("epoch")
    b.set_ylabel("rectangle-metric accuracy")
    b.set_ylim(0, 1)
    b.grid(alpha=0.3)
    b.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)
