"""Shapes, decoding and weight loading of the two networks."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from grasp.models import build_model, load_checkpoint, save_checkpoint
from grasp.models.anchors import even_angles
from grasp.models.multigrasp import MultiGraspConfig, MultiGraspNet
from grasp.models.singlegrasp import VGG19_LAYOUT, SingleGraspConfig, SingleGraspNet, vgg19_features
from grasp.training.targets import build_targets


def test_multigrasp_shapes_and_scores_in_unit_interval():
    cfg = MultiGraspConfig(anchors=[[30, 15, 0.0], [30, 15, 1.0], [20, 10, -1.0]])
    net = MultiGraspNet(cfg).eval()
    x = torch.rand(2, 3, 224, 224) * 255
    with torch.no_grad():
        logits, offsets = net(x)
        rects, scores = net.predict(x)
    assert logits.shape == (2, 3, 14, 14) and offsets.shape == (2, 3, 5, 14, 14)
    assert rects.shape == (2, 3 * 14 * 14, 5) and scores.shape == (2, 3 * 14 * 14)
    assert float(scores.min()) >= 0 and float(scores.max()) <= 1


def test_zero_offsets_decode_to_anchors_at_patch_centres():
    cfg = MultiGraspConfig(anchors=[[30, 15, 0.5]])
    net = MultiGraspNet(cfg)
    rects = net.decode(torch.zeros(1, 1, 5, 14, 14))
    assert torch.allclose(rects[0, 0, :, 3, 5], torch.tensor([5.5 * 16, 3.5 * 16, 30, 15, 0.5]))


def test_targets_decode_back_to_the_labelled_rectangle():
    anchors = np.array([[30, 15, 0.0], [30, 15, np.pi / 2 - 0.2]])
    cfg = MultiGraspConfig(anchors=anchors.tolist())
    net = MultiGraspNet(cfg)
    rect = np.array([[100.3, 57.9, 36.0, 12.0, 1.2]])
    labels, offsets = build_targets(rect, np.zeros((0, 5)), anchors, 14, 16)
    a, row, col = np.argwhere(labels == 1)[0]
    assert (row, col, a) == (3, 6, 1)
    decoded = net.decode(torch.from_numpy(offsets)[None])[0, a, :, row, col]
    assert np.allclose(decoded.numpy(), rect[0], atol=1e-4)


def test_vgg19_front_matches_torchvision_layout_and_loads_a_state_dict(tmp_path):
    feats = vgg19_features(1.0)
    convs = [m for m in feats if isinstance(m, torch.nn.Conv2d)]
    assert len(convs) == 16 and [c.out_channels for c in convs] == [v for v in VGG19_LAYOUT if v != "M"]
    # the indices of torchvision's vgg19().features: conv at 0, relu 1, ..., last max-pool at 36
    assert isinstance(feats[36], torch.nn.MaxPool2d) and len(feats) == 37
    state = {f"features.{k}": torch.randn_like(v) for k, v in feats.state_dict().items()}
    state["classifier.0.weight"] = torch.zeros(1)  # a full torchvision state dict has more keys
    path = tmp_path / "vgg19.pth"
    torch.save(state, path)
    net = SingleGraspNet(SingleGraspConfig(width_mult=1.0))
    assert net.load_backbone(path, freeze=4) == 32
    assert torch.equal(net.features[0].weight, state["features.0.weight"])
    assert not net.features[2].weight.requires_grad and net.features[5].weight.requires_grad


def test_backbone_file_without_features_is_refused(tmp_path):
    path = tmp_path / "other.pth"
    torch.save({"fc.weight": torch.zeros(2)}, path)
    with pytest.raises(ValueError, match="features"):
        SingleGraspNet(SingleGraspConfig(width_mult=0.125)).load_backbone(path, 2)


def test_singlegrasp_outputs_one_rect_inside_the_image():
    net = SingleGraspNet(SingleGraspConfig(width_mult=0.125)).eval()
    with torch.no_grad():
        rects, scores = net.predict(torch.rand(3, 3, 224, 224) * 255)
    assert rects.shape == (3, 1, 5) and scores.shape == (3, 1)
    r = rects[:, 0]
    assert bool(((r[:, :4] >= 0) & (r[:, :4] <= 224)).all())
    assert bool((r[:, 4].abs() <= np.pi / 2 + 1e-6).all())


def test_singlegrasp_hypotheses_and_the_most_confident_one_served():
    k = 4
    net = SingleGraspNet(SingleGraspConfig(width_mult=0.125, hypotheses=k)).eval()
    last = net.box_branch[-1]
    assert last.out_features == 5 * k  # x, y, w, h of each, then the K confidence logits
    x = torch.rand(3, 3, 224, 224) * 255
    with torch.no_grad():
        rects, logits = net(x)
        last.bias[4 * k :] = torch.tensor([0.0, 9.0, -3.0, 1.0])  # hypothesis 1 the most confident
        last.weight[4 * k :] = 0
        rects, logits = net(x)
        served, scores = net.predict(x)
    assert rects.shape == (3, k, 5) and logits.shape == (3, k)
    assert served.shape == (3, 1, 5) and scores.shape == (3, 1)
    assert torch.equal(served[:, 0], rects[:, 1]) and torch.allclose(scores, torch.sigmoid(torch.tensor(9.0)))
    assert len({tuple(r.tolist()) for r in rects[0]}) == k  # distinct hypotheses from the start
    start = SingleGraspNet(SingleGraspConfig(width_mult=0.125, hypotheses=k)).angle_branch[-1].bias.detach().numpy()
    assert np.allclose(0.5 * np.arctan2(start[1::2], start[::2]), even_angles(k), atol=1e-6)


def test_one_hypothesis_keeps_the_plain_nets_layers():
    plain, multi = SingleGraspNet(SingleGraspConfig(width_mult=0.125)), SingleGraspConfig(width_mult=0.125,
                                                                                           hypotheses=3)
    assert plain.box_branch[-1].out_features == 4 and plain.angle_branch[-1].out_features == 2
    saved = {k: v for k, v in plain.config.to_dict().items() if k not in ("hypotheses", "wta_epsilon",
                                                                           "confidence_weight")}
    again = build_model("singlegrasp", saved)  # a checkpoint written before hypotheses existed
    again.load_state_dict(plain.state_dict())
    assert again.config.hypotheses == 1
    with pytest.raises(RuntimeError, match="size mismatch"):
        SingleGraspNet(multi).load_state_dict(plain.state_dict())
    with pytest.raises(ValueError, match="hypotheses"):
        SingleGraspNet(SingleGraspConfig(width_mult=0.125, hypotheses=0))


@pytest.mark.parametrize("arch,cfg", [("multigrasp", {"anchors": [[20.0, 10.0, 0.3]]}),
                                      ("singlegrasp", {"width_mult": 0.125}),
                                      ("objdet", {"classes": ["a", "b"], "input_size": 224})])
def test_checkpoint_round_trip_is_weights_only(tmp_path, arch, cfg):
    model = build_model(arch, cfg)
    save_checkpoint(tmp_path / "m.pt", model, epoch=3)
    raw = torch.load(tmp_path / "m.pt", weights_only=True)  # fails on pickled modules
    assert raw["arch"] == arch and raw["epoch"] == 3 and "state_dict" in raw
    loaded, _ = load_checkpoint(tmp_path / "m.pt")
    x = torch.rand(1, 3, 224, 224) * 255
    with torch.no_grad():
        assert torch.allclose(model.eval().predict(x)[0], loaded.predict(x)[0])


def test_the_shipped_detector_checkpoint_loads_as_every_checkpoint_does(tmp_path):
    """objdet-v6.pt was written before the detector shared the grasp nets' format: it loads the same way, and
    written again in that format it holds the same weights."""
    from grasp.models.objdet import ObjDet

    shipped = Path(__file__).resolve().parents[2] / "models" / "checkpoints" / "objdet-v6.pt"
    model, ckpt = load_checkpoint(shipped)
    assert isinstance(model, ObjDet) and not model.training and ckpt["arch"] == "objdet"
    assert model.config.classes == tuple(ckpt["classes"]) and model.config.input_size == 256
    assert model.config.normalization == (model.config.mean, model.config.std)
    save_checkpoint(tmp_path / "again.pt", model, metrics=ckpt["metrics"])
    again, raw = load_checkpoint(tmp_path / "again.pt")
    assert raw["config"] == model.config.to_dict() and raw["normalization"]["mean"] == list(model.config.mean)
    for name, value in model.state_dict().items():
        assert torch.equal(again.state_dict()[name], value), name
