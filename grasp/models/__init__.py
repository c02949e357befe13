"""The two grasp networks and the tool detector, their configs, and checkpoint save / load.

A checkpoint is a plain dict saved with ``torch.save`` and read with
``weights_only=True`` (never a pickled module)::

    {"arch": "multigrasp" | "singlegrasp" | "objdet", "config": {...}, "state_dict": {...},
     "train_config": {...}, "metrics": {...}, "epoch": int, "optimizer": {...}}

Detector checkpoints written before the shared training loop (``models/checkpoints/objdet-v*.pt``) hold the
same ``arch``, ``config`` and ``state_dict`` keys (with ``classes`` and no ``epoch``) and load alike.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch
from torch import nn

from grasp.models.multigrasp import MultiGraspConfig, MultiGraspNet
from grasp.models.objdet import ObjDet, ObjDetConfig
from grasp.models.singlegrasp import SingleGraspConfig, SingleGraspNet

ARCHS: dict[str, tuple[type, type]] = {
    "multigrasp": (MultiGraspConfig, MultiGraspNet),
    "singlegrasp": (SingleGraspConfig, SingleGraspNet),
    "objdet": (ObjDetConfig, ObjDet),
}


def build_model(arch: str, config: dict[str, Any] | None = None) -> nn.Module:
    """A fresh network of ``arch`` from a config dict (defaults where keys are missing)."""
    if arch not in ARCHS:
        raise ValueError(f"unknown model {arch!r}; choose from {sorted(ARCHS)}")
    cfg_cls, net_cls = ARCHS[arch]
    fields = dict(config or {})
    for key, value in fields.items():
        if isinstance(value, list) and key != "anchors":
            fields[key] = tuple(value)
    return net_cls(cfg_cls(**fields))


def arch_of(model: nn.Module) -> str:
    """The ``ARCHS`` name of ``model``'s class."""
    for name, (_, net_cls) in ARCHS.items():
        if isinstance(model, net_cls):
            return name
    raise TypeError(f"not a grasp network: {type(model).__name__}")


def save_checkpoint(path: str | Path, model: nn.Module, **extra: Any) -> None:
    """Write a weights-only checkpoint (state dict + config + ``extra``) atomically."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {
        "arch": arch_of(model),
        "config": model.config.to_dict(),
        "state_dict": model.state_dict(),
        "normalization": dict(zip(("mean", "std"), map(list, model.config.normalization), strict=True)),
        **extra,
    }
    tmp = path.with_suffix(path.suffix + ".tmp")
    torch.save(payload, tmp)
    tmp.replace(path)


def load_checkpoint(path: str | Path, map_location: str = "cpu") -> tuple[nn.Module, dict[str, Any]]:
    """Rebuild the network of a checkpoint; returns (model in eval mode, the checkpoint dict)."""
    ckpt = torch.load(path, map_location=map_location, weights_only=True)
    if not isinstance(ckpt, dict) or "arch" not in ckpt:
        raise ValueError(f"{path} is not a grasp checkpoint (no 'arch' key)")
    model = build_model(ckpt["arch"], ckpt["config"])
    model.load_state_dict(ckpt["state_dict"])
    return model.eval(), ckpt


__all__ = ["ARCHS", "MultiGraspConfig", "MultiGraspNet", "ObjDet", "ObjDetConfig", "SingleGraspConfig",
           "SingleGraspNet", "build_model", "load_checkpoint", "save_checkpoint"]
