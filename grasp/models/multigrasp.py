"""Multi-grasp network (paper §3.3): a fully convolutional anchor-based grasp detector.

The image is a grid of ``stride`` x ``stride`` patches; each patch has one
candidate per anchor (w, h, theta) found by k-means on the training labels.
The trunk is either the paper's (``trunk="scratch"``: Scale blocks, stride-2 conv,
and Residual blocks with instance norm and skip connections) or the first
``trunk_blocks`` blocks of the ImageNet EfficientNet-Lite0 (``trunk="lite0"``, 11
blocks = stride 16).  An optional 3x3 depthwise + 1x1 neck (``head_width`` > 0)
feeds two 1x1 heads: a score map (H x W x NA) and the offsets (H x W x NA x 5) of
paper eq. 1-5:

    cx = ax + tx * stride      cy = ay + ty * stride
    w  = aw * exp(tw)          h  = ah * exp(th)       theta = a_theta + t_theta

with the anchor centre (ax, ay) at the patch centre.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

import torch
from torch import nn

from grasp.models.common import IMAGENET_MEAN, IMAGENET_STD, Normalize, conv_norm_act
from grasp.models.efficientnet_lite import LITE_MEAN, LITE_STD, EfficientNetLite0, lite0_stride
from grasp.models.symmetry import SYMMETRIES, apply_op, check_symmetries, transform

# Offsets are clamped before exp() so an untrained net cannot overflow.
MAX_LOG_SCALE = 4.0


@dataclass
class MultiGraspConfig:
    """Architecture of :class:`MultiGraspNet`; saved in checkpoints and ONNX metadata."""

    input_size: int = 224
    trunk: str = "scratch"  # "scratch" (the paper's, instance norm) | "lite0" (EfficientNet-Lite0, ImageNet)
    trunk_blocks: int = 11  # lite0 only: leading blocks kept (11 = stride 16, 112 channels)
    frozen_layers: int = 0  # lite0 only: stem + leading blocks frozen in training (EfficientNetLite0.freeze)
    head_width: int = 0  # > 0: a 3x3 depthwise + 1x1 (this many channels) neck before the 1x1 heads
    stem_width: int = 16
    widths: tuple[int, ...] = (32, 64, 128)  # one Scale block per entry (stride 2 each)
    res_blocks: tuple[int, ...] = (1, 2, 2)  # Residual blocks after each Scale block
    expand: int = 2  # inverted-bottleneck expansion inside Residual blocks
    anchors: list[list[float]] = field(default_factory=lambda: [[40.0, 20.0, 0.0]])  # (w, h, theta)
    # Platt calibration of the exported score, sigmoid(score_scale * logit + score_shift), fitted on executed
    # trials (grasp.evaluation.calibration); (1, 0) = the raw sigmoid.  Training never uses it.
    score_scale: float = 1.0
    score_shift: float = 0.0
    # Exported rectangles' width (the commanded opening) times this; chosen on validation trials when labels
    # measure the contact distance (sim scenes) rather than Cornell's object-spanning opening.  Not in training.
    opening_scale: float = 1.0

    @property
    def stride(self) -> int:
        if self.trunk == "lite0":
            return lite0_stride(self.trunk_blocks)
        return 2 ** (1 + len(self.widths))

    @property
    def normalization(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """(mean, std) on the 0..255 scale that the trunk's first layer expects."""
        return (LITE_MEAN, LITE_STD) if self.trunk == "lite0" else (IMAGENET_MEAN, IMAGENET_STD)

    @property
    def num_anchors(self) -> int:
        return len(self.anchors)

    def to_dict(self) -> dict:
        return asdict(self)


class ScaleBlock(nn.Sequential):
    """Halve the resolution: stride-2 3x3 conv, instance norm, ReLU."""

    def __init__(self, cin: int, cout: int) -> None:
        super().__init__(*conv_norm_act(cin, cout, stride=2))


class ResidualBlock(nn.Module):
    """x + f(x), f = 1x1 expand -> 3x3 depthwise -> 1x1 project, instance norm throughout."""

    def __init__(self, width: int, expand: int) -> None:
        super().__init__()
        hidden = width * expand
        self.body = nn.Sequential(
            conv_norm_act(width, hidden, kernel=1),
            conv_norm_act(hidden, hidden, groups=hidden),
            conv_norm_act(hidden, width, kernel=1, act=False),
        )
        self.act = nn.ReLU(inplace=True)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.act(x + self.body(x))


class MultiGraspNet(nn.Module):
    """Input images (Tensor[N, 3, S, S], RGB 0..255) -> grasp candidates.

    ``forward`` returns the raw heads: score logits (Tensor[N, NA, H, W]) and
    offsets (Tensor[N, NA, 5, H, W]).  :meth:`predict` decodes them into the
    export contract: rects (Tensor[N, NA*H*W, 5]) and scores (Tensor[N, NA*H*W]).
    """

    def __init__(self, config: MultiGraspConfig) -> None:
        super().__init__()
        self.config = config
        # the trunk starts with the normalisation (non-persistent buffers: v1/v2 checkpoints load unchanged)
        if config.trunk == "lite0":
            lite = EfficientNetLite0(config.trunk_blocks)
            self.trunk = nn.Sequential(Normalize(*config.normalization), lite)
            cin = lite.out_channels
        elif config.trunk == "scratch":
            layers: list[nn.Module] = [Normalize(*config.normalization), *conv_norm_act(3, config.stem_width, stride=2)]
            cin = config.stem_width
            for width, n_res in zip(config.widths, config.res_blocks, strict=True):
                layers.append(ScaleBlock(cin, width))
                layers.extend(ResidualBlock(width, config.expand) for _ in range(n_res))
                cin = width
            self.trunk = nn.Sequential(*layers)
        else:
            raise ValueError(f"unknown trunk {config.trunk!r}; choose 'scratch' or 'lite0'")
        self.neck = nn.Identity()
        if config.head_width:
            self.neck = nn.Sequential(
                nn.Conv2d(cin, cin, 3, padding=1, groups=cin, bias=False), nn.BatchNorm2d(cin), nn.ReLU(inplace=True),
                nn.Conv2d(cin, config.head_width, 1, bias=False), nn.BatchNorm2d(config.head_width),
                nn.ReLU(inplace=True))
            cin = config.head_width
        na = config.num_anchors
        self.score_head = nn.Conv2d(cin, na, 1)
        self.offset_head = nn.Conv2d(cin, na * 5, 1)
        self.register_buffer("anchors", torch.tensor(config.anchors, dtype=torch.float32), persistent=False)
        nn.init.zeros_(self.offset_head.weight)
        nn.init.zeros_(self.offset_head.bias)

        if config.trunk == "lite0" and config.frozen_layers:
            lite.freeze(config.frozen_layers)

    def load_backbone(self, path: str | Path, freeze: int) -> int:
        """Load the ImageNet EfficientNet-Lite0 weights into a ``lite0`` trunk and freeze its first
        ``freeze`` units (stem, blocks); returns the tensors loaded."""
        if self.config.trunk != "lite0":
            raise ValueError(f"pretrained weights need trunk 'lite0', not {self.config.trunk!r}")
        n = self.trunk[1].load_pretrained(path)
        self.trunk[1].freeze(freeze)
        self.config.frozen_layers = freeze
        return n

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        f = self.neck(self.trunk(x))
        n, _, h, w = f.shape
        return self.score_head(f), self.offset_head(f).view(n, self.config.num_anchors, 5, h, w)

    def anchor_grid(self, h: int, w: int) -> torch.Tensor:
        """Anchors at every patch centre, (NA, 5, H, W) as (ax, ay, aw, ah, a_theta)."""
        s = self.config.stride
        ys = (torch.arange(h, dtype=torch.float32, device=self.anchors.device) + 0.5) * s
        xs = (torch.arange(w, dtype=torch.float32, device=self.anchors.device) + 0.5) * s
        na = self.config.num_anchors
        ax = xs.view(1, 1, w).expand(na, h, w)
        ay = ys.view(1, h, 1).expand(na, h, w)
        a = self.anchors.view(na, 3, 1, 1).expand(na, 3, h, w)
        return torch.cat([ax[:, None], ay[:, None], a], 1)

    def decode(self, offsets: torch.Tensor) -> torch.Tensor:
        """Offsets (N, NA, 5, H, W) -> rectangles (N, NA, 5, H, W) in input pixels."""
        h, w = offsets.shape[-2:]
        a = self.anchor_grid(h, w)[None]
        s = float(self.config.stride)
        t = offsets
        return torch.stack(
            [
                a[:, :, 0] + t[:, :, 0] * s,
                a[:, :, 1] + t[:, :, 1] * s,
                a[:, :, 2] * torch.exp(t[:, :, 2].clamp(-MAX_LOG_SCALE, MAX_LOG_SCALE)),
                a[:, :, 3] * torch.exp(t[:, :, 3].clamp(-MAX_LOG_SCALE, MAX_LOG_SCALE)),
                a[:, :, 4] + t[:, :, 4],
            ],
            2,
        )

    def predict(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Images -> (rects (N, K, 5), scores (N, K)), K = NA * H * W (export contract)."""
        return self.contract(*self(x))

    def contract(self, logits: torch.Tensor, offsets: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Raw heads (N, NA, H, W), (N, NA, 5, H, W) -> the contract's rects (N, K, 5) and calibrated scores (N, K)."""
        rects = self.decode(offsets)
        n = logits.shape[0]
        rects = rects.permute(0, 1, 3, 4, 2).reshape(n, -1, 5)
        if self.config.opening_scale != 1.0:
            rects = torch.cat([rects[..., :2], rects[..., 2:3] * self.config.opening_scale, rects[..., 3:]], -1)
        if (self.config.score_scale, self.config.score_shift) != (1.0, 0.0):
            logits = logits * self.config.score_scale + self.config.score_shift
        return rects, torch.sigmoid(logits).reshape(n, -1)


# Each generator of grasp.models.symmetry is a reflection of the image: the angle maps as below (geometry.py's
# convention, theta counter-clockwise on screen), so an angle offset changes sign; (tx, ty) are negated or swapped.
_ANGLE_MAP = {"h": lambda t: -t, "v": lambda t: -t, "t": lambda t: math.pi / 2 - t}
_ANCHOR_ATOL = 1e-3  # radians / pixels: anchors that one symmetry maps onto each other


def anchor_permutation(anchors: list[list[float]], op: str) -> list[int]:
    """perm[j] = the anchor that anchor j (w, h, theta) becomes under the generator ``op``.

    ValueError when the anchors are not closed under it (k-means anchors need not be; the shipped ones,
    six angles 30 degrees apart from 15, are closed under all eight symmetries).
    """
    perm = []
    for w, h, theta in anchors:
        mapped = _ANGLE_MAP[op](theta)
        match = [i for i, (wi, hi, ti) in enumerate(anchors)
                 if abs(wi - w) < _ANCHOR_ATOL and abs(hi - h) < _ANCHOR_ATOL
                 and abs(math.remainder(ti - mapped, math.pi)) < _ANCHOR_ATOL]
        if len(match) != 1:
            raise ValueError(f"anchor {(w, h, theta)} has no unique image under symmetry {op!r}: "
                             "these anchors are not closed under it")
        perm.append(match[0])
    return perm


class SymmetryAveraged(nn.Module):
    """A :class:`MultiGraspNet` whose ``predict`` averages its raw heads over ``symmetries`` of the input.

    Each transformed image's score logits and offsets are mapped back to the untransformed grid and anchors
    (cell for cell and anchor for anchor: the grid is square and symmetric, the anchors closed under the
    symmetries), averaged, then decoded and calibrated as the net's own ``predict``. ``("",)`` is the net itself.
    """

    def __init__(self, model: MultiGraspNet, symmetries: tuple[str, ...] = SYMMETRIES) -> None:
        super().__init__()
        self.model, self.symmetries, self.config = model, check_symmetries(symmetries), model.config
        ops = {op for word in self.symmetries for op in word}
        self.perms = {op: anchor_permutation(model.config.anchors, op) for op in ops}

    def _undo(self, logits: torch.Tensor, offsets: torch.Tensor, word: str) -> tuple[torch.Tensor, torch.Tensor]:
        for op in reversed(word):  # each generator is its own inverse, and so is its anchor permutation
            perm = self.perms[op]
            logits, offsets = apply_op(logits, op)[:, perm], apply_op(offsets, op)[:, perm]
            tx, ty, tw, th, tt = offsets.unbind(2)
            tx, ty = {"h": (-tx, ty), "v": (tx, -ty), "t": (ty, tx)}[op]
            offsets = torch.stack([tx, ty, tw, th, -tt], 2)
        return logits, offsets

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Images (N, 3, S, S) -> the averaged raw heads, as :meth:`MultiGraspNet.forward`: score logits
        (N, NA, H, W) and offsets (N, NA, 5, H, W).  The transformed images run as one batch (N * views)."""
        n_views = len(self.symmetries)
        logits, offsets = self.model(torch.cat([transform(x, w) for w in self.symmetries]))
        views = [self._undo(lg, off, w) for lg, off, w in
                 zip(logits.chunk(n_views), offsets.chunk(n_views), self.symmetries, strict=True)]
        return torch.stack([lg for lg, _ in views]).mean(0), torch.stack([off for _, off in views]).mean(0)

    def predict(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Images (N, 3, S, S) -> rects (N, K, 5), scores (N, K), as :meth:`MultiGraspNet.predict`."""
        return self.model.contract(*self(x))
