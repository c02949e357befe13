"""Single-grasp network (paper §3.2): a convolutional front and two regression branches.

The front is the paper's VGG-19 (``backbone="vgg19"``) or the ImageNet EfficientNet-Lite0
(``backbone="lite0"``: all 16 blocks, stride 32, then a 1x1 conv to ``lite_reduce`` channels so
the branches' first layers stay small).  The VGG front has torchvision's ``vgg19().features`` layout (same
module indices, so an ImageNet state dict of that model loads into
``features`` when ``width_mult == 1``).  ``width_mult`` < 1 narrows every conv
for CPU budgets.  One branch predicts the angle as (cos 2θ, sin 2θ), which is
continuous across θ ≡ θ + π; the other predicts x, y, w, h as fractions of the
input size.

With ``hypotheses`` K > 1 (multiple-hypothesis prediction, Rupprecht et al. 2017) both branches predict K
rectangles, and the box branch also a confidence logit per rectangle (trained by
``grasp.losses.hypothesis_loss``: winner-takes-all regression, confidence that the rectangle meets the
metric); :meth:`SingleGraspNet.predict`, so the exported graph, serves the most confident one.  K = 1 is the
plain net (v3's layers and state dict).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import torch
from torch import nn

from grasp.models.anchors import even_angles
from grasp.models.common import IMAGENET_MEAN, IMAGENET_STD, Normalize
from grasp.models.efficientnet_lite import LITE_MEAN, LITE_STD, EfficientNetLite0

POOL_SIZE = 7
# torchvision's configuration "E" (VGG-19): conv widths, "M" = 2x2 max-pool.
VGG19_LAYOUT: tuple[int | str, ...] = (64, 64, "M", 128, 128, "M", 256, 256, 256, 256, "M",
                                       512, 512, 512, 512, "M", 512, 512, 512, 512, "M")


@dataclass
class SingleGraspConfig:
    """Architecture of :class:`SingleGraspNet`; saved in checkpoints and ONNX metadata."""

    input_size: int = 224
    backbone: str = "vgg19"  # "vgg19" (the paper's) | "lite0" (EfficientNet-Lite0, ImageNet)
    lite_reduce: int = 64  # lite0 only: channels of the 1x1 conv after the trunk
    width_mult: float = 1.0
    hidden: int = 256
    dropout: float = 0.2
    frozen_layers: int = 0  # with pretrained weights: leading VGG modules / Lite0 units (stem + blocks) frozen
    hypotheses: int = 1  # K rectangles per image; > 1 adds a confidence logit each and serves the most confident
    wta_epsilon: float = 0.05  # K > 1: the regression weight shared by the hypotheses that did not win
    confidence_weight: float = 1.0  # K > 1: weight of the confidence's binary cross-entropy

    @property
    def normalization(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """(mean, std) on the 0..255 scale that the front's first layer expects."""
        return (LITE_MEAN, LITE_STD) if self.backbone == "lite0" else (IMAGENET_MEAN, IMAGENET_STD)

    def to_dict(self) -> dict:
        return asdict(self)


def vgg19_features(width_mult: float = 1.0) -> nn.Sequential:
    """The VGG-19 front with torchvision's module order, widths scaled by ``width_mult``."""
    layers: list[nn.Module] = []
    cin = 3
    for v in VGG19_LAYOUT:
        if v == "M":
            layers.append(nn.MaxPool2d(2, 2))
        else:
            cout = max(8, int(round(int(v) * width_mult)))
            layers += [nn.Conv2d(cin, cout, 3, padding=1), nn.ReLU(inplace=True)]
            cin = cout
    return nn.Sequential(*layers)


class SingleGraspNet(nn.Module):
    """Images (Tensor[N, 3, S, S], RGB 0..255) -> K rectangle hypotheses per image, one served.

    ``forward`` returns rects (Tensor[N, K, 5]) in input pixels and confidence logits (Tensor[N, K], zeros
    when K = 1); :meth:`predict` the export contract: the most confident rect (Tensor[N, 1, 5]) and its
    confidence (Tensor[N, 1]; 1 when K = 1).
    """

    def __init__(self, config: SingleGraspConfig) -> None:
        super().__init__()
        self.config = config
        self.normalize = Normalize(*config.normalization)
        if config.backbone == "lite0":
            if config.input_size != POOL_SIZE * 32:
                raise ValueError(f"the lite0 front needs input_size {POOL_SIZE * 32} (a {POOL_SIZE}x{POOL_SIZE} map)")
            self.lite = EfficientNetLite0()
            self.features = nn.Sequential(self.lite, nn.Conv2d(self.lite.out_channels, config.lite_reduce, 1),
                                          nn.ReLU(inplace=True))
            cout = config.lite_reduce * POOL_SIZE**2
            if config.frozen_layers:
                self.lite.freeze(config.frozen_layers)
        elif config.backbone == "vgg19":
            self.features = vgg19_features(config.width_mult)
            cout = self.features[-3].out_channels * POOL_SIZE**2
        else:
            raise ValueError(f"unknown backbone {config.backbone!r}; choose 'vgg19' or 'lite0'")
        # keep a 7x7 map (as torchvision's VGG): a global average would discard where the object is.  Lite0
        # (stride 32) gives 7x7 at 224 already; an identity there also keeps the ONNX graph free of an
        # adaptive pool over a shape the exporter cannot see through TF padding.
        self.pool = nn.AdaptiveAvgPool2d(POOL_SIZE) if config.backbone == "vgg19" else nn.Identity()

        def branch(n_out: int) -> nn.Sequential:
            return nn.Sequential(nn.Flatten(), nn.Linear(cout, config.hidden), nn.ReLU(inplace=True),
                                 nn.Dropout(config.dropout), nn.Linear(config.hidden, n_out))

        k = config.hypotheses
        if k < 1:
            raise ValueError(f"hypotheses must be >= 1, got {k}")
        self.angle_branch = branch(2 * k)
        self.box_branch = branch(4 * k + (k if k > 1 else 0))  # x, y, w, h of each, then K confidence logits
        if k > 1:  # start the hypotheses at even angles, so that each wins the labels of its own sector
            with torch.no_grad():
                two_theta = torch.as_tensor(2 * even_angles(k), dtype=torch.float32)
                self.angle_branch[-1].bias.copy_(torch.stack([two_theta.cos(), two_theta.sin()], 1).reshape(-1))
        for m in self.features if config.backbone == "vgg19" else ():
            if isinstance(m, nn.Conv2d):  # He init (as torchvision's VGG): trainable from scratch
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
                nn.init.zeros_(m.bias)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        f = self.pool(self.features(self.normalize(x)))
        n, k, s = x.shape[0], self.config.hypotheses, float(self.config.input_size)
        cs = self.angle_branch(f).reshape(n, k, 2)
        theta = 0.5 * torch.atan2(cs[..., 1], cs[..., 0])
        out = self.box_branch(f)
        box = torch.sigmoid(out[:, : 4 * k].reshape(n, k, 4)) * s
        logits = out[:, 4 * k :] if k > 1 else torch.zeros(n, 1, dtype=out.dtype, device=out.device)
        return torch.cat([box, theta[..., None]], 2), logits

    def predict(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        rects, logits = self(x)
        if self.config.hypotheses == 1:
            return rects, torch.ones_like(logits)
        best, index = logits.max(1, keepdim=True)
        return torch.gather(rects, 1, index[..., None].expand(-1, -1, 5)), torch.sigmoid(best)

    def load_backbone(self, path: str | Path, freeze: int) -> int:
        """Load ImageNet weights into the front (a torchvision VGG-19 state dict with ``features.*``, or the
        Lite0 wheel's file); freeze the first ``freeze`` modules / units.  Returns the tensors loaded."""
        if self.config.backbone == "lite0":
            n = self.lite.load_pretrained(path)
            self.lite.freeze(freeze)
            self.config.frozen_layers = freeze
            return n
        state = torch.load(path, map_location="cpu", weights_only=True)
        feats = {k[len("features."):]: v for k, v in state.items() if k.startswith("features.")}
        if not feats:
            raise ValueError(f"{path} holds no 'features.*' tensors of a VGG-19 state dict")
        missing, unexpected = self.features.load_state_dict(feats, strict=True), None
        del missing, unexpected
        for i, module in enumerate(self.features):
            if i < freeze:
                for p in module.parameters():
                    p.requires_grad_(False)
        self.config.frozen_layers = freeze
        return len(feats)
