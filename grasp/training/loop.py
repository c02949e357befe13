"""The one training loop of every network (the grasp nets and the tool detector).

A network brings a :class:`Task`: its model, its training set (items: dicts of tensors, ``set_epoch``), its loss
terms and its validation metrics.  The loop owns the rest: data-parallel ranks (``torchrun``: gloo on CPU, nccl on
GPUs), AdamW with linear warm-up then cosine decay (over steps, or over the wall-clock budget
``time_limit_s`` when that runs out first), gradient clipping, the progress bar, one ``log.jsonl`` row per epoch
(``epoch``, ``step``, ``lr``, ``train_s``, ``loss_<term>``, ``val_<metric>``), weights-only checkpoints
(``grasp.models.save_checkpoint``: ``last.pt`` with the optimizer, ``best.pt`` at the best ``best_key``; the
run's :class:`~grasp.training.train.TrainConfig` in both), resume from ``last.pt`` and a PNG of the curves.
"""

from __future__ import annotations

import json
import logging
import math
import os
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import torch
import torch.distributed as dist
from torch import nn
from torch.nn.parallel import DistributedDataParallel
from torch.utils.data import DataLoader, Dataset
from torch.utils.data.distributed import DistributedSampler
from tqdm import tqdm

from grasp.models import load_checkpoint, save_checkpoint

if TYPE_CHECKING:
    from grasp.training.train import TrainConfig

log = logging.getLogger("grasp.train")

GRAD_CLIP_NORM = 10.0
LAST, BEST, LOG, CURVES = "last.pt", "best.pt", "log.jsonl", "curves.png"


@dataclass
class Task:
    """What a network brings to the loop.

    ``loss(net, model, batch)``: the loss terms (``total`` among them) of a batch already on the device (``net`` is
    ``model`` or its data-parallel wrapper); ``validate(model, device)``: the validation metrics, ``best_key``
    among them (higher is better); ``curves``: the metrics plotted, on the axis ``curve_label``; ``summary``: what
    the run's result adds (data sizes, classes).
    """

    model: nn.Module
    data: Dataset
    loss: Callable[[nn.Module, nn.Module, dict[str, torch.Tensor]], dict[str, torch.Tensor]]
    validate: Callable[[nn.Module, torch.device], dict[str, Any]]
    best_key: str
    curves: tuple[str, ...]
    curve_label: str
    summary: dict[str, Any] = field(default_factory=dict)


# builds the task of a run: (settings, the model resumed from last.pt or None, the device) -> Task
TaskBuilder = Callable[["TrainConfig", "nn.Module | None", torch.device], Task]


def distributed() -> tuple[int, int]:
    """(rank, world size), joining the process group when ``torchrun`` started several processes."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world > 1 and not dist.is_initialized():
        dist.init_process_group("nccl" if torch.cuda.is_available() else "gloo")
    return (dist.get_rank(), world) if world > 1 else (0, 1)


def lr_factor(step: int, total: int, warmup: int, elapsed: float = 0.0) -> float:
    """Linear warm-up over ``warmup`` steps, then cosine decay to 0 over the rest of the ``total`` steps, or
    over the fraction ``elapsed`` of a time budget when that is further on."""
    if step < warmup:
        return (step + 1) / warmup
    done = max((step - warmup) / max(1, total - warmup), elapsed)
    return 0.5 * (1 + math.cos(math.pi * min(done, 1.0)))


def init_model(cfg: TrainConfig) -> nn.Module:
    """The network of ``cfg.init`` (fine-tuning), which must be a ``cfg.arch`` checkpoint, in training mode."""
    model, ckpt = load_checkpoint(cfg.init)
    if ckpt["arch"] != cfg.arch:
        raise ValueError(f"--init {cfg.init} is a {ckpt['arch']} checkpoint, not {cfg.arch}")
    log.info("initialised from %s", cfg.init)
    return model.train()


def run(cfg: TrainConfig, build: TaskBuilder, progress: bool = True) -> dict[str, Any]:
    """Run (or resume from ``cfg.out``/last.pt) a training run of the task ``build`` makes; returns
    ``best_<best_key>``, ``epochs`` and the task's summary."""
    rank, world = distributed()
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed + rank)
    cuda = torch.cuda.is_available()
    device = torch.device("cuda", rank % torch.cuda.device_count()) if cuda else torch.device("cpu")
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    start_epoch, best, history, opt_state, resumed = 0, -1.0, [], None, None
    if (out / LAST).exists():
        resumed, ckpt = load_checkpoint(out / LAST)
        if ckpt["train_config"] != asdict(cfg):
            log.warning("resuming %s whose saved config differs from the given one; using the saved model", out)
        start_epoch, best, history, opt_state = ckpt["epoch"] + 1, ckpt["best"], ckpt["history"], ckpt["optimizer"]
        if rank == 0:
            log.info("resumed from %s at epoch %d", out / LAST, start_epoch)
    task = build(cfg, resumed, device)
    model = task.model.to(device)
    net = DistributedDataParallel(model) if world > 1 else model
    sampler = DistributedSampler(task.data, world, rank, seed=cfg.seed) if world > 1 else None
    loader = DataLoader(task.data, cfg.batch_size, shuffle=sampler is None, sampler=sampler, drop_last=True,
                        generator=torch.Generator().manual_seed(cfg.seed))
    params = [p for p in model.parameters() if p.requires_grad]
    opt = torch.optim.AdamW(params, lr=cfg.lr, weight_decay=cfg.weight_decay)
    if opt_state:
        opt.load_state_dict(opt_state)
    steps_per_epoch = max(1, len(loader))
    total_steps = cfg.epochs * steps_per_epoch
    warmup = cfg.warmup_steps or int(cfg.warmup_epochs * steps_per_epoch)
    step, t_start = start_epoch * steps_per_epoch, time.perf_counter()

    def elapsed() -> float:
        return (time.perf_counter() - t_start) / cfg.time_limit_s if cfg.time_limit_s else 0.0

    def stop() -> bool:
        return bool(cfg.max_steps and step >= cfg.max_steps) or elapsed() >= 1.0

    for epoch in range(start_epoch, cfg.epochs):
        task.data.set_epoch(epoch)
        if sampler:
            sampler.set_epoch(epoch)
        net.train()
        t0, sums, n = time.perf_counter(), {}, 0
        bar = tqdm(loader, desc=f"epoch {epoch + 1}/{cfg.epochs}", disable=rank != 0 or not progress, leave=False)
        for batch in bar:
            if stop():
                break
            for g in opt.param_groups:
                g["lr"] = cfg.lr * lr_factor(step, total_steps, warmup, elapsed())
            terms = task.loss(net, model, {k: v.to(device) for k, v in batch.items()})
            opt.zero_grad(set_to_none=True)
            terms["total"].backward()
            torch.nn.utils.clip_grad_norm_(params, GRAD_CLIP_NORM)
            opt.step()
            step, n = step + 1, n + 1
            for k, v in terms.items():
                sums[k] = sums.get(k, 0.0) + float(v.detach())
            bar.set_postfix(loss=f"{sums['total'] / n:.3f}")
        if rank == 0:
            train_s = time.perf_counter() - t0
            metrics = task.validate(model, device)
            row = {"epoch": epoch + 1, "step": step, "lr": opt.param_groups[0]["lr"], "train_s": round(train_s, 1),
                   **{f"loss_{k}": v / max(n, 1) for k, v in sums.items()},
                   **{f"val_{k}": v for k, v in metrics.items()}}
            history.append(row)
            log.info("epoch %d: loss %.4f val %s %.3f (%.0f s)", epoch + 1, row.get("loss_total", math.nan),
                     task.best_key, metrics[task.best_key], train_s)
            with open(out / LOG, "a") as f:
                f.write(json.dumps(row) + "\n")
            extra = {"train_config": asdict(cfg), "epoch": epoch, "history": history, "metrics": metrics}
            if metrics[task.best_key] > best:
                best = metrics[task.best_key]
                save_checkpoint(out / BEST, model, **extra, best=best, optimizer={})
            save_checkpoint(out / LAST, model, **extra, best=best, optimizer=opt.state_dict())
            plot_history(history, out / CURVES, task.curves, task.curve_label)
        if world > 1:
            dist.barrier()
        if stop():
            break
    if world > 1:
        dist.destroy_process_group()
    return {f"best_{task.best_key}": best, "epochs": len(history), **task.summary}


def plot_history(history: list[dict], path: Path, curves: tuple[str, ...], label: str) -> None:
    """Training loss and the ``curves`` (``val_`` metrics in [0, 1]) against epoch, as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ep = [h["epoch"] for h in history]
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4))
    a.plot(ep, [h.get("loss_total", math.nan) for h in history], label="train loss")
    a.set_xlabel("epoch")
    a.set_ylabel("loss")
    a.legend()
    for k in curves:
        b.plot(ep, [h[k] for h in history], label=k)
    b.set_xlabel("epoch")
    b.set_ylabel(label)
    b.set_ylim(0, 1)
    b.grid(alpha=0.3)
    b.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)
