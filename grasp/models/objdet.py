"""A small single-stage anchor-free object detector (YOLO / FCOS style) for the tool case study.

Backbone: a stem and three stride-2 stages (strides 2, 4, 8, 16) of conv-BN-SiLU
blocks; a light top-down neck merges the stride-16 features into the stride-8
map; a decoupled head (YOLOX style: a box branch and a class branch)
predicts per stride-8 cell an objectness logit (trained
against a centre heatmap), class logits and box distances (left, top, right,
bottom from the cell centre, in strides, ``exp`` parametrised).

:meth:`ObjDet.predict` gives the exported layout (see ``grasp.objdet_post``):
``boxes`` [N, K, 4] x0, y0, x1, y1 in input pixels and ``scores`` [N, K, C] =
sigmoid(objectness) x softmax(class), K = cells of the stride-8 grid.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import torch
import torch.nn.functional as F
from torch import nn

from grasp.models.common import IMAGENET_MEAN, IMAGENET_STD, Normalize
from grasp.models.symmetry import SYMMETRIES, apply_op, check_symmetries, transform

ARCH = "objdet"
MAX_LOG_DISTANCE = 6.0  # exp(6) strides: more than any box in the input
OBJ_PRIOR = 0.01  # initial objectness probability (focal-loss style bias init)


@dataclass
class ObjDetConfig:
    """Architecture of the detector; ``classes`` are its class names in output order."""

    classes: tuple[str, ...] = ("object",)
    input_size: int = 256
    widths: tuple[int, int, int, int] = (12, 24, 48, 96)  # stride 2, 4, 8, 16
    neck_width: int = 48
    stride: int = 8
    mean: tuple[float, float, float] = IMAGENET_MEAN
    std: tuple[float, float, float] = IMAGENET_STD
    extra: dict = field(default_factory=dict)

    @property
    def num_classes(self) -> int:
        return len(self.classes)

    @property
    def normalization(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """(mean, std) on the 0..255 scale, as the grasp nets' configs state theirs."""
        return self.mean, self.std

    def to_dict(self) -> dict:
        d = asdict(self)
        d["classes"] = list(self.classes)
        return d


def cbs(cin: int, cout: int, stride: int = 1, kernel: int = 3) -> nn.Sequential:
    """Conv -> BatchNorm -> SiLU."""
    return nn.Sequential(
        nn.Conv2d(cin, cout, kernel, stride, kernel // 2, bias=False), nn.BatchNorm2d(cout), nn.SiLU(inplace=True)
    )


class ObjDet(nn.Module):
    """The detector; ``forward`` gives raw maps (N, 5 + C, S/8, S/8): objectness, box (4), classes."""

    def __init__(self, config: ObjDetConfig) -> None:
        super().__init__()
        if config.stride != 8:
            raise ValueError("the head runs at stride 8")
        self.config = config
        w1, w2, w3, w4 = config.widths
        self.norm = Normalize(config.mean, config.std)
        self.stem = cbs(3, w1, 2)
        self.s4 = nn.Sequential(cbs(w1, w2, 2), cbs(w2, w2))
        self.s8 = nn.Sequential(cbs(w2, w3, 2), cbs(w3, w3), cbs(w3, w3))
        self.s16 = nn.Sequential(cbs(w3, w4, 2), cbs(w4, w4), cbs(w4, w4))
        nw = config.neck_width
        self.lat8 = cbs(w3, nw, kernel=1)
        self.lat16 = cbs(w4, nw, kernel=1)
        self.neck = cbs(nw, nw)
        # decoupled head (YOLOX style): one branch for objectness + box, one for the classes
        self.reg = nn.Sequential(cbs(nw, nw), nn.Conv2d(nw, 5, 1))
        self.cls = nn.Sequential(cbs(nw, nw), nn.Conv2d(nw, config.num_classes, 1))
        with torch.no_grad():
            self.reg[-1].weight.mul_(0.01)
            self.reg[-1].bias.zero_()
            self.reg[-1].bias[0] = float(torch.logit(torch.tensor(OBJ_PRIOR)))
            self.reg[-1].bias[1:5] = float(torch.log(torch.tensor(2.0)))

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        """image (N, 3, S, S) RGB 0..255 -> raw maps (N, 5 + C, S/8, S/8)."""
        x = self.stem(self.norm(image))
        f8 = self.s8(self.s4(x))
        f16 = self.s16(f8)
        up = F.interpolate(self.lat16(f16), size=f8.shape[-2:], mode="nearest")
        f = self.neck(self.lat8(f8) + up)
        return torch.cat([self.reg(f), self.cls(f)], dim=1)

    def grid(self, h: int, w: int, device: torch.device | None = None) -> torch.Tensor:
        """Cell centres (h * w, 2) in input pixels, row-major."""
        s = self.config.stride
        ys, xs = torch.meshgrid(
            torch.arange(h, device=device, dtype=torch.float32),
            torch.arange(w, device=device, dtype=torch.float32),
            indexing="ij",
        )
        return torch.stack([(xs.reshape(-1) + 0.5) * s, (ys.reshape(-1) + 0.5) * s], dim=-1)

    def decode(self, raw: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """raw (N, 5 + C, h, w) -> obj logits (N, K), boxes (N, K, 4) xyxy px, class logits (N, K, C), ltrb."""
        n, _, h, w = raw.shape
        flat = raw.flatten(2).transpose(1, 2)  # N, K, 5 + C
        ltrb = torch.exp(flat[..., 1:5].clamp(max=MAX_LOG_DISTANCE)) * self.config.stride
        c = self.grid(h, w, raw.device)
        boxes = torch.cat([c - ltrb[..., :2], c + ltrb[..., 2:]], dim=-1)
        return flat[..., 0], boxes, flat[..., 5:], ltrb

    def predict(self, image: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """image (N, 3, S, S) -> boxes (N, K, 4) xyxy input px, scores (N, K, C) in [0, 1]."""
        obj, boxes, cls, _ = self.decode(self(image))
        scores = torch.sigmoid(obj)[..., None] * torch.softmax(cls, dim=-1)
        return boxes, scores


_LTRB = {"h": (2, 1, 0, 3), "v": (0, 3, 2, 1), "t": (1, 0, 3, 2)}  # where l, t, r, b go under each generator


def _undo(raw: torch.Tensor, word: str) -> torch.Tensor:
    """Raw maps (N, 5 + C, h, w) of an image transformed by ``word`` -> the maps of the untransformed image."""
    for op in reversed(word):  # each generator is its own inverse
        raw = apply_op(raw, op)
        order = [1 + i for i in _LTRB[op]]
        raw = torch.cat([raw[:, :1], raw[:, order], raw[:, 5:]], dim=1)
    return raw


class SymmetryAveraged(nn.Module):
    """An :class:`ObjDet` whose ``predict`` averages its boxes and scores over ``symmetries`` of the input.

    Each transformed image's raw maps are mapped back to the untransformed grid (cell for cell: the grid is
    square and symmetric), decoded, and the boxes (N, K, 4) and scores (N, K, C) are averaged over the
    symmetries. ``symmetries=("",)`` is the model itself.
    """

    def __init__(self, model: ObjDet, symmetries: tuple[str, ...] = SYMMETRIES) -> None:
        super().__init__()
        self.model, self.symmetries, self.config = model, check_symmetries(symmetries), model.config

    def predict(self, image: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """image (N, 3, S, S) -> boxes (N, K, 4), scores (N, K, C), as :meth:`ObjDet.predict`.

        The transformed images run as one batch (N * len(symmetries)).
        """
        raws = self.model(torch.cat([transform(image, w) for w in self.symmetries])).chunk(len(self.symmetries))
        raw = torch.cat([_undo(r, w) for r, w in zip(raws, self.symmetries, strict=True)])
        obj, boxes, cls, _ = self.model.decode(raw)
        scores = torch.sigmoid(obj)[..., None] * torch.softmax(cls, dim=-1)
        n = image.shape[0]
        return boxes.unflatten(0, (-1, n)).mean(0), scores.unflatten(0, (-1, n)).mean(0)
