"""Torch datasets over ``grasp.data`` samples: augmentation and per-network targets."""

from __future__ import annotations

import numpy as np
import torch
from torch.utils.data import Dataset

from grasp.data.augment import AugmentConfig, augment
from grasp.data.base import GraspDataset
from grasp.training.targets import build_targets

MAX_GT = 64  # ground-truth rectangles kept per image for the single-grasp loss


class CachedSamples:
    """Images and labels of a subset of a dataset, decoded once and kept in memory."""

    def __init__(self, dataset: GraspDataset, indices: np.ndarray, size: int) -> None:
        self.images, self.positives, self.negatives, self.ids = [], [], [], []
        for i in indices:
            s = dataset[int(i)]
            if s.image.shape[:2] != (size, size):
                raise ValueError(f"{s.sample_id}: image {s.image.shape[:2]} is not {size}x{size}; "
                                 "train on crops of the network's input size")
            self.images.append(s.image)
            self.positives.append(s.positives)
            self.negatives.append(s.negatives)
            self.ids.append(s.sample_id)

    def __len__(self) -> int:
        return len(self.images)

    def repeat(self, times: int) -> None:
        """Hold these samples ``times`` over, in place (the arrays are shared, not copied): oversampling."""
        for name in ("images", "positives", "negatives", "ids"):
            setattr(self, name, getattr(self, name) * times)


class EpochSeeded(Dataset):
    """A training set whose augmentation is seeded by (seed, epoch, item): the same run draws the same batches,
    resumed or not (the shared loop calls :meth:`set_epoch` before each epoch)."""

    def __init__(self, seed: int) -> None:
        self.seed, self.epoch = seed, 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def rng(self, i: int) -> np.random.Generator:
        """The random generator of item ``i`` in this epoch."""
        return np.random.default_rng((self.seed, self.epoch, i))


class GraspTrainingSet(EpochSeeded):
    """Augmented samples with the targets of one network.

    Items: ``image`` (Tensor[3, S, S] float 0..255) and, for ``multigrasp``,
    ``labels`` (Tensor[NA, G, G] int8) and ``offsets`` (Tensor[NA, 5, G, G]);
    for ``singlegrasp``, ``gt`` (Tensor[MAX_GT, 5]) and ``gt_mask`` (Tensor[MAX_GT] bool).
    """

    def __init__(self, cache: CachedSamples, arch: str, augment_cfg: AugmentConfig, seed: int,
                 anchors: np.ndarray | None = None, stride: int = 16, size: int = 224,
                 ignore_radius: int = 0) -> None:
        super().__init__(seed)
        self.cache, self.arch, self.aug, self.ignore_radius = cache, arch, augment_cfg, ignore_radius
        self.anchors, self.stride, self.size = anchors, stride, size

    def __len__(self) -> int:
        return len(self.cache)

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        image, (pos, neg) = augment(self.cache.images[i], [self.cache.positives[i], self.cache.negatives[i]],
                                    self.rng(i), self.aug)
        item = {"image": torch.from_numpy(image).permute(2, 0, 1).float()}
        if self.arch == "multigrasp":
            labels, offsets = build_targets(pos, neg, self.anchors, self.size // self.stride, self.stride,
                                            self.ignore_radius)
            item["labels"] = torch.from_numpy(labels)
            item["offsets"] = torch.from_numpy(offsets)
        else:
            keep = (pos[:, 0] >= 0) & (pos[:, 0] < self.size) & (pos[:, 1] >= 0) & (pos[:, 1] < self.size)
            pos = pos[keep][:MAX_GT] if keep.any() else pos[:MAX_GT]
            gt = np.zeros((MAX_GT, 5), dtype=np.float32)
            gt[: len(pos)] = pos
            mask = np.zeros(MAX_GT, dtype=bool)
            mask[: len(pos)] = True
            item["gt"] = torch.from_numpy(gt)
            item["gt_mask"] = torch.from_numpy(mask)
        return item
