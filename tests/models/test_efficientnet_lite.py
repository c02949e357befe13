"""The EfficientNet-Lite0 module and the ImageNet weights of its wheel: real weights, real image."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from PIL import Image

from grasp.models import build_model
from grasp.models.efficientnet_lite import LITE_MEAN, LITE_STD, EfficientNetLite0, SameConv2d, lite0_weights_path

SPATULA_CROP = "pcd0408_1r.jpg"
IMAGENET_SPATULA = 813


@pytest.fixture(scope="module")
def weights():
    return lite0_weights_path()


def test_imagenet_weights_classify_the_spatula_crop(cornell_root, weights):
    net = EfficientNetLite0(classifier=True)
    assert net.load_pretrained(weights) == len(net.state_dict())
    image = np.asarray(Image.open(cornell_root / SPATULA_CROP).convert("RGB"), dtype=np.float32)
    x = (torch.from_numpy(image).permute(2, 0, 1)[None] - torch.tensor(LITE_MEAN).view(1, 3, 1, 1)) \
        / torch.tensor(LITE_STD).view(1, 3, 1, 1)
    with torch.no_grad():
        p = net.eval()(x).softmax(1)[0]
    assert int(p.argmax()) == IMAGENET_SPATULA
    assert float(p[IMAGENET_SPATULA]) > 0.9


def test_trunk_to_block_11_is_stride_16_with_112_channels(weights):
    trunk = EfficientNetLite0(num_blocks=11)
    trunk.load_pretrained(weights)
    with torch.no_grad():
        f = trunk.eval()(torch.zeros(1, 3, 224, 224))
    assert trunk.stride == 16 and f.shape == (1, 112, 14, 14)


def test_same_padding_is_tensorflows_asymmetric_one():
    conv = SameConv2d(1, 1, 3, 2, bias=False)
    torch.nn.init.ones_(conv.weight)
    with torch.no_grad():
        y = conv(torch.ones(1, 1, 4, 4))
    # TF "SAME" on 4 -> 2 pads 0 before and 1 after: the first output sees a full 3x3 window
    assert y.shape == (1, 1, 2, 2) and float(y[0, 0, 0, 0]) == 9.0 and float(y[0, 0, 1, 1]) == 4.0


def test_frozen_units_keep_imagenet_statistics_and_get_no_gradient(weights):
    net = build_model("multigrasp", {"trunk": "lite0", "head_width": 32, "anchors": [[40, 20, 0.0]]})
    net.load_backbone(weights, freeze=3)
    lite = net.trunk[1]
    before = lite._bn0.running_mean.clone()
    net.train()
    logits, offsets = net(torch.rand(2, 3, 224, 224) * 255)
    (logits.mean() + offsets.mean()).backward()
    assert torch.equal(lite._bn0.running_mean, before) and not lite._bn0.training
    assert lite._conv_stem.weight.grad is None and lite._blocks[1]._depthwise_conv.weight.grad is None
    assert lite._blocks[2]._depthwise_conv.weight.grad is not None and lite._blocks[2].training
    assert net.config.frozen_layers == 3


def test_wrong_state_dict_is_refused(tmp_path):
    path = tmp_path / "other.pth"
    torch.save({"features.0.weight": torch.zeros(1)}, path)
    with pytest.raises(ValueError, match="not an EfficientNet-Lite0 state dict"):
        EfficientNetLite0().load_pretrained(path)
