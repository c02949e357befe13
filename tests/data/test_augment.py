"""grasp.data.augment: image and rectangles are transformed consistently (pixels, corners, angles)."""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np
import pytest

from grasp.data.augment import AugmentConfig, affine_rects, augment
from grasp.geometry import angle_diff, to_corners

SIZE = 160
BASE_RGB = np.array([40, 80, 120])
PAINT = np.array([250, 20, 200])
RECT = np.array([[82.0, 76.0, 56.0, 18.0, 0.4]])  # elongated, so its image has a clear axis
MARGIN_PX = 2.5  # interpolation blurs about one pixel at the rectangle's border
COLOUR_TOL = 3
ANGLE_TOL = np.deg2rad(2.0)
GEOMETRY_ONLY = AugmentConfig(rotation_deg=180.0, scale_range=(0.85, 1.15), translate_px=20.0,
                              gain_range=(1.0, 1.0), offset_range=0.0, noise_std_max=0.0, background=True)
# Centres (0, 0), (1, 0), (0, 1): their images are the columns of the affine map.
PROBES = np.array([[0.0, 0.0, 1.0, 1.0, 0.0], [1.0, 0.0, 1.0, 1.0, 0.0], [0.0, 1.0, 1.0, 1.0, 0.0]])


def painted_image(rect: np.ndarray = RECT) -> np.ndarray:
    """Textured base image (SIZE, SIZE, 3) uint8 with ``rect`` filled in PAINT (sub-pixel corners)."""
    yy, xx = np.mgrid[:SIZE, :SIZE]
    image = np.clip(BASE_RGB + ((xx // 8 + yy // 8) % 2)[..., None] * 30, 0, 255).astype(np.uint8)
    pts = np.round(to_corners(rect)[0] * 16).astype(np.int32)
    cv2.fillPoly(image, [pts], tuple(int(c) for c in PAINT), lineType=cv2.LINE_8, shift=4)
    return image


def affine_from_probes(probes: np.ndarray) -> np.ndarray:
    """The 2x3 map x -> M x applied to the probe centres."""
    c0, c1, c2 = probes[:, :2]
    return np.column_stack([c1 - c0, c2 - c0, c0])


def grid_in_rect(rect: np.ndarray, inset: float, n: int = 15) -> np.ndarray:
    """Points (n*n, 2) spread over ``rect`` (5,) shrunk by ``inset`` on every side."""
    cx, cy, w, h, t = rect
    s, q = np.meshgrid(np.linspace(-1, 1, n) * (w / 2 - inset), np.linspace(-1, 1, n) * (h / 2 - inset))
    u = np.array([np.cos(t), -np.sin(t)])
    v = np.array([-np.sin(t), -np.cos(t)])
    return np.array([cx, cy]) + s.reshape(-1, 1) * u + q.reshape(-1, 1) * v


def ring_around_rect(rect: np.ndarray, gap: float) -> np.ndarray:
    """Points (K, 2) on the boundary of ``rect`` grown by ``gap``."""
    cx, cy, w, h, t = rect
    grown = to_corners(np.array([[cx, cy, w + 2 * gap, h + 2 * gap, t]]))[0]
    edges = [grown[i] + np.linspace(0, 1, 20)[:, None] * (grown[(i + 1) % 4] - grown[i]) for i in range(4)]
    return np.concatenate(edges)


def pixels(image: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Colours (K, 3) at the pixels nearest to the points that lie inside the image."""
    ij = np.round(pts).astype(int)
    ok = np.all((ij >= 0) & (ij < SIZE), axis=1)
    return image[ij[ok, 1], ij[ok, 0]].astype(int)


@pytest.mark.parametrize("mirror", [0.0, 1.0])
@pytest.mark.parametrize("seed", range(6))
def test_rectangle_pixels_follow_the_rectangle(seed, mirror):
    image = painted_image()
    cfg = replace(GEOMETRY_ONLY, mirror=mirror)
    out, (rect, probes) = augment(image, [RECT, PROBES], np.random.default_rng(seed), cfg)
    assert out.shape == image.shape and out.dtype == np.uint8
    r = rect[0]
    inside = pixels(out, grid_in_rect(r, MARGIN_PX))
    assert len(inside) == 15 * 15  # the rectangle stayed in view
    assert np.abs(inside - PAINT).max() <= COLOUR_TOL
    outside = pixels(out, ring_around_rect(r, 2 * MARGIN_PX))
    assert len(outside) and np.abs(outside - PAINT).sum(axis=1).min() > 100
    # the painted blob's centre, area and long axis are the rectangle's
    mask = np.abs(out.astype(int) - PAINT).sum(axis=2) < 60
    ys, xs = np.nonzero(mask)
    m = affine_from_probes(probes)
    scale = np.sqrt(abs(np.linalg.det(m[:, :2])))
    assert np.linalg.det(m[:, :2]) < 0 if mirror else np.linalg.det(m[:, :2]) > 0  # a mirror reverses the turn
    assert np.mean(xs) == pytest.approx(r[0], abs=0.5) and np.mean(ys) == pytest.approx(r[1], abs=0.5)
    assert mask.sum() == pytest.approx(r[2] * r[3], rel=0.06)
    assert r[2] == pytest.approx(RECT[0, 2] * scale) and r[3] == pytest.approx(RECT[0, 3] * scale)
    cov = np.cov(np.stack([xs, ys]))
    dx, dy = np.linalg.eigh(cov)[1][:, -1]
    assert angle_diff(np.arctan2(-dy, dx), r[4]) < ANGLE_TOL  # theta is counter-clockwise as seen


@pytest.mark.parametrize("seed", range(6))
def test_corners_follow_cv2_transform(seed):
    rects = np.array([[30.0, 40.0, 20.0, 8.0, 1.3], [120.0, 90.0, 44.0, 12.0, -0.7],
                      [80.0, 80.0, 10.0, 30.0, 0.0]])
    _, (moved, probes) = augment(painted_image(), [rects, PROBES], np.random.default_rng(seed), GEOMETRY_ONLY)
    m = affine_from_probes(probes)
    assert np.allclose(m[:, :2].T @ m[:, :2], np.linalg.det(m[:, :2]) * np.eye(2))  # a similarity
    want = cv2.transform(to_corners(rects).reshape(-1, 1, 2), m).reshape(-1, 4, 2)
    got = to_corners(moved)
    # the same corners, in order, up to theta + pi (which starts the corners on the far edge)
    err = np.minimum(np.abs(got - want).max((1, 2)), np.abs(got - want[:, [2, 3, 0, 1]]).max((1, 2)))
    assert err.max() < 1e-9
    assert np.all((moved[:, 4] >= -np.pi / 2) & (moved[:, 4] < np.pi / 2))


def test_positive_rotation_is_counter_clockwise_as_seen():
    """A bar right of the centre, turned by +90 degrees, ends up above the centre and vertical."""
    bar = np.array([[110.0, 80.0, 40.0, 10.0, 0.0]])
    image = painted_image(bar)
    m = cv2.getRotationMatrix2D((SIZE / 2, SIZE / 2), 90.0, 1.0)
    out = cv2.warpAffine(image, m, (SIZE, SIZE))
    moved = affine_rects(bar, m, 1.0, np.deg2rad(90.0))[0]
    assert moved[:2] == pytest.approx([80.0, 50.0])
    assert angle_diff(moved[4], np.pi / 2) == pytest.approx(0.0, abs=1e-12)
    for x, y in ((80, 50), (80, 35), (80, 65)):
        assert np.abs(out[y, x].astype(int) - PAINT).max() <= COLOUR_TOL
    for x, y in ((110, 80), (80, 110), (65, 50)):
        assert np.abs(out[y, x].astype(int) - PAINT).sum() > 100
    assert np.abs(pixels(out, grid_in_rect(moved, MARGIN_PX)) - PAINT).max() <= COLOUR_TOL


def test_off_changes_nothing():
    image = painted_image()
    out, (rect,) = augment(image, [RECT], np.random.default_rng(0), AugmentConfig.off())
    assert np.array_equal(out, image)
    assert np.allclose(rect, RECT)


def test_photometric_changes_pixels_not_rectangles():
    cfg = AugmentConfig(rotation_deg=0.0, scale_range=(1.0, 1.0), translate_px=0.0, background=False)
    image = painted_image()
    out, (rect,) = augment(image, [RECT], np.random.default_rng(1), cfg)
    again, _ = augment(image, [RECT], np.random.default_rng(1), cfg)
    assert np.array_equal(out, again)  # seeded
    assert np.allclose(rect, RECT)
    assert out.dtype == np.uint8 and not np.array_equal(out, image)
    assert np.abs(out.astype(int) - image).mean() > 1.0


@pytest.mark.parametrize("background", [True, False])
def test_uncovered_border_is_one_background_colour(background):
    cfg = AugmentConfig(rotation_deg=45.0, scale_range=(0.6, 0.7), translate_px=0.0, gain_range=(1.0, 1.0),
                        offset_range=0.0, noise_std_max=0.0, background=background)
    out, (probes,) = augment(painted_image(), [PROBES], np.random.default_rng(2), cfg)
    covered = cv2.warpAffine(np.full((SIZE, SIZE), 255, np.uint8), affine_from_probes(probes), (SIZE, SIZE))
    border = out[covered == 0]
    assert len(border) > 1000
    assert len(np.unique(border, axis=0)) == 1
    if not background:
        assert np.all(border == 0)


def test_empty_rect_arrays_pass_through():
    out, (empty,) = augment(painted_image(), [np.zeros((0, 5))], np.random.default_rng(0), GEOMETRY_ONLY)
    assert empty.shape == (0, 5)
