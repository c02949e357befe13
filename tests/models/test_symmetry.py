"""The input symmetries and the multi-grasp net averaged over them (grasp.models.symmetry, multigrasp)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from grasp.geometry import angle_diff
from grasp.models.multigrasp import MultiGraspConfig, MultiGraspNet, SymmetryAveraged, anchor_permutation
from grasp.models.symmetry import SYMMETRIES, parse_symmetries, transform

CLOSED = [[30.0, 15.0, math.radians(a)] for a in (-75, -45, -15, 15, 45, 75)]  # the shipped nets' anchor angles


def test_each_word_is_undone_by_its_reverse_and_the_eight_are_distinct():
    x = torch.arange(2 * 5 * 5, dtype=torch.float32).reshape(2, 5, 5)
    images = {w: transform(x, w) for w in SYMMETRIES}
    assert len({tuple(v.flatten().tolist()) for v in images.values()}) == 8
    for w, y in images.items():
        torch.testing.assert_close(transform(y, w[::-1]), x)
    assert parse_symmetries("all") == SYMMETRIES and parse_symmetries("h, v") == ("", "h", "v")
    assert parse_symmetries("") == ("",)
    with pytest.raises(ValueError, match="symmetries"):
        parse_symmetries("h,x")


def test_anchor_permutation_maps_angles_and_refuses_anchors_that_are_not_closed():
    assert anchor_permutation(CLOSED, "h") == [5, 4, 3, 2, 1, 0]  # theta -> -theta
    assert anchor_permutation(CLOSED, "t") == [2, 1, 0, 5, 4, 3]  # theta -> pi/2 - theta (-75 -> 165 = -15)
    with pytest.raises(ValueError, match="not closed"):
        anchor_permutation([[30.0, 15.0, 0.0], [30.0, 15.0, 0.3]], "h")


def _back(rect: np.ndarray, word: str, size: int) -> np.ndarray:
    """A rectangle found in the image transformed by ``word`` -> the same rectangle in the image itself."""
    cx, cy, w, h, theta = rect
    for op in reversed(word):
        if op == "h":
            cx, theta = size - cx, -theta
        elif op == "v":
            cy, theta = size - cy, -theta
        else:
            cx, cy, theta = cy, cx, math.pi / 2 - theta
    return np.array([cx, cy, w, h, theta])


def test_the_averaged_net_finds_the_same_grasps_in_every_mirror_image():
    torch.manual_seed(0)
    net = MultiGraspNet(MultiGraspConfig(input_size=64, anchors=CLOSED, score_scale=0.7, score_shift=0.2,
                                         opening_scale=1.3)).eval()
    for p in net.parameters():  # weights far from the init, so the plain net is not symmetric
        p.data.normal_(0, 0.3)
    avg = SymmetryAveraged(net)
    image = torch.rand(1, 3, 64, 64) * 255
    with torch.no_grad():
        torch.testing.assert_close(SymmetryAveraged(net, ("",)).predict(image), net.predict(image))
        rects, scores = avg.predict(image)
        plain_scores = net.predict(image)[1]
        for word in ("h", "v", "t", "thv"):
            r, s = avg.predict(transform(image, word))
            # the same scores, cell for cell moved: the sorted lists agree, and so does each grasp's geometry
            torch.testing.assert_close(s.sort().values, scores.sort().values, atol=1e-5, rtol=0)
            for i in scores[0].argsort(descending=True)[:5].tolist():
                j = int((s[0] - scores[0, i]).abs().argmin())
                back = _back(r[0, j].numpy(), word, 64)
                np.testing.assert_allclose(back[:4], rects[0, i, :4].numpy(), atol=1e-3)
                assert angle_diff(back[4], float(rects[0, i, 4])) < 1e-4
            mirrored_plain = net.predict(transform(image, word))[1]
            assert (mirrored_plain.sort().values - plain_scores.sort().values).abs().max() > 1e-3
    with pytest.raises(ValueError, match="not closed"):
        SymmetryAveraged(MultiGraspNet(MultiGraspConfig(input_size=64, anchors=[[30.0, 15.0, 0.3]])), ("", "t"))
