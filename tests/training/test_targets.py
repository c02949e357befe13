"""grasp.training.targets: anchor labels and offsets that decode back to the labelled rectangles."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from grasp.geometry import angle_diff
from grasp.models.multigrasp import MultiGraspConfig, MultiGraspNet
from grasp.training.targets import BACKGROUND, IGNORE, NEGATIVE, POSITIVE, build_targets, closest_anchor, encode

ANCHORS = np.array([[40.0, 20.0, -np.pi / 3], [40.0, 20.0, 0.0], [40.0, 20.0, np.pi / 3], [20.0, 20.0, 0.0]])
# A small network (its decode is the one under test); stride 2 ** (1 + 3) = 16, grid 224 / 16 = 14.
CONFIG = MultiGraspConfig(input_size=224, stem_width=4, widths=(4, 4, 4), res_blocks=(0, 0, 0),
                          anchors=ANCHORS.tolist())
STRIDE = CONFIG.stride
GRID = CONFIG.input_size // STRIDE


def decode(offsets: np.ndarray) -> np.ndarray:
    """Offsets (NA, 5, G, G) -> rectangles (NA, 5, G, G) through MultiGraspNet.decode."""
    net = MultiGraspNet(CONFIG)
    with torch.no_grad():
        return net.decode(torch.from_numpy(offsets)[None].float())[0].double().numpy()


def cell_rect(col: int, row: int, dx: float, dy: float, w: float, h: float, t: float) -> list[float]:
    return [(col + dx) * STRIDE, (row + dy) * STRIDE, w, h, t]


def test_config_is_the_expected_grid():
    assert (STRIDE, GRID) == (16, 14)


def test_positive_gets_plus_one_at_its_anchor_and_decodes_back():
    pos = np.array([
        cell_rect(5, 7, 0.2, 0.9, 44.0, 18.0, np.pi / 3 + 0.1),  # anchor 2
        cell_rect(0, 13, 0.5, 0.5, 38.0, 22.0, -np.pi / 3 - 0.2),  # anchor 0
        cell_rect(13, 0, 0.99, 0.01, 21.0, 19.0, 0.1),  # anchor 3 (square-ish)
    ])
    labels, offsets = build_targets(pos, np.zeros((0, 5)), ANCHORS, GRID, STRIDE)
    assert labels.shape == (4, GRID, GRID) and labels.dtype == np.int8
    assert offsets.shape == (4, 5, GRID, GRID) and offsets.dtype == np.float32
    where = {(a, r, c) for a, r, c in zip(*np.nonzero(labels), strict=True)}
    assert where == {(2, 7, 5), (0, 13, 0), (3, 0, 13)}
    assert np.all(labels[labels != BACKGROUND] == POSITIVE)
    rects = decode(offsets)
    for (a, row, col), want in zip([(2, 7, 5), (0, 13, 0), (3, 0, 13)], pos, strict=True):
        got = rects[a, :, row, col]
        assert got[:4] == pytest.approx(want[:4], abs=1e-3)
        assert angle_diff(got[4], want[4]) == pytest.approx(0.0, abs=1e-5)
    untouched = labels == BACKGROUND
    assert np.all(offsets.transpose(0, 2, 3, 1)[untouched] == 0)


def test_angle_offset_wraps_around_pi():
    """A rectangle at +85 degrees is closest to an anchor at -60 ... via the wrap; offsets stay small."""
    pos = np.array([cell_rect(3, 3, 0.5, 0.5, 40.0, 20.0, np.deg2rad(-85.0))])
    anchors = np.array([[40.0, 20.0, np.deg2rad(80.0)], [40.0, 20.0, 0.0]])
    labels, offsets = build_targets(pos, np.zeros((0, 5)), anchors, GRID, STRIDE)
    assert labels[0, 3, 3] == POSITIVE
    assert offsets[0, 4, 3, 3] == pytest.approx(np.deg2rad(15.0), abs=1e-6)


def test_negatives_give_minus_one_and_no_offsets():
    neg = np.array([cell_rect(2, 9, 0.5, 0.5, 40.0, 20.0, 0.05), cell_rect(11, 4, 0.1, 0.7, 40.0, 20.0, 1.0)])
    labels, offsets = build_targets(np.zeros((0, 5)), neg, ANCHORS, GRID, STRIDE)
    assert {(a, r, c) for a, r, c in zip(*np.nonzero(labels), strict=True)} == {(1, 9, 2), (2, 4, 11)}
    assert np.all(labels[labels != BACKGROUND] == NEGATIVE)
    assert not offsets.any()


def test_positive_wins_over_a_negative_at_the_same_anchor():
    r = cell_rect(6, 6, 0.5, 0.5, 40.0, 20.0, 0.0)
    labels, _ = build_targets(np.array([r]), np.array([r]), ANCHORS, GRID, STRIDE)
    assert labels[1, 6, 6] == POSITIVE and np.count_nonzero(labels) == 1


def test_rectangles_outside_the_grid_or_empty_are_ignored():
    pos = np.array([[-3.0, 50.0, 40.0, 20.0, 0.0], [50.0, 224.0, 40.0, 20.0, 0.0],
                    [50.0, 50.0, 0.0, 20.0, 0.0]])
    labels, offsets = build_targets(pos, pos, ANCHORS, GRID, STRIDE)
    assert not labels.any() and not offsets.any()


def test_closest_anchor_and_encode():
    rects = np.array([[30.0, 30.0, 40.0, 20.0, 0.9], [30.0, 30.0, 18.0, 22.0, 0.2],
                      [30.0, 30.0, 40.0, 20.0, -1.2]])
    assert closest_anchor(rects, ANCHORS).tolist() == [2, 3, 0]
    off = encode(rects, ANCHORS, np.array([2, 3, 0]), np.array([[1, 1], [1, 1], [1, 1]]), STRIDE)
    # centre (30, 30) in cell (1, 1) whose centre is (24, 24): dx = dy = 6 / 16
    assert np.allclose(off[:, :2], 6.0 / STRIDE)
    assert off[0, 2:4] == pytest.approx([0.0, 0.0])
    assert off[1, 2:4] == pytest.approx([np.log(18 / 20), np.log(22 / 20)])
    assert off[0, 4] == pytest.approx(0.9 - np.pi / 3)


def test_ignore_radius_spares_the_neighbours_of_a_positive_but_not_labelled_anchors():
    pos = np.array([cell_rect(5, 7, 0.5, 0.5, 40.0, 20.0, 0.0)])  # anchor 1
    neg = np.array([cell_rect(6, 7, 0.5, 0.5, 40.0, 20.0, 0.0)])  # same anchor, the patch to the right
    labels, _ = build_targets(pos, neg, ANCHORS, GRID, STRIDE, ignore_radius=1)
    assert labels[1, 7, 5] == POSITIVE and labels[1, 7, 6] == NEGATIVE
    assert (labels[1, 6:9, 4:7] == IGNORE).sum() == 7  # 9 patches minus the positive and the negative
    assert np.all(labels[[0, 2, 3]] == BACKGROUND) and (labels == IGNORE).sum() == 7
    plain, _ = build_targets(pos, neg, ANCHORS, GRID, STRIDE)
    assert not np.any(plain == IGNORE)
