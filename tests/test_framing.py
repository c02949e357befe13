"""grasp.framing: frames of any size to the network input and rectangles back."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from grasp.framing import CORNELL_METRES_PER_PIXEL, DEFAULT_SCALE, PAD_VALUE, Framing, frame_to_input, scale_for
from grasp.geometry import angle_diff

NET = 224
# A resized disc's centroid lands within a fraction of a pixel.  Framing maps net = s * frame + offset
# while cv2.resize samples pixel centres (net + 0.5 = s * (frame + 0.5)): a (s - 1) / 2 px bias, 0.15 px
# at the default scale, is expected; a misplaced half-pixel offset (0.5 px) is not.
CENTROID_TOL = 0.4


def spot_frame(h: int, w: int, x: int, y: int, radius: int = 12) -> np.ndarray:
    """A dark frame (h, w, 3) with a bright disc at (x, y)."""
    frame = np.full((h, w, 3), 30, dtype=np.uint8)
    cv2.circle(frame, (x, y), radius, (250, 250, 250), -1)
    return frame


def bright_centroid(image: np.ndarray) -> np.ndarray:
    ys, xs = np.nonzero(image[..., 0] > 140)
    return np.array([xs.mean(), ys.mean()])


def test_to_net_and_to_frame_are_inverse():
    rng = np.random.default_rng(0)
    rects = np.column_stack([rng.uniform(0, 640, 100), rng.uniform(0, 480, 100), rng.uniform(5, 80, (100, 2)),
                             rng.uniform(-1.5, 1.5, 100)])
    framing = Framing(0.7, -112.0, -56.0)
    net = framing.to_net(rects)
    assert np.allclose(net[:, 2:4], rects[:, 2:4] * 0.7)
    back = framing.to_frame(net)
    assert np.allclose(back[:, :4], rects[:, :4])
    assert np.allclose(angle_diff(back[:, 4], rects[:, 4]), 0.0, atol=1e-12)
    assert np.allclose(framing.to_net(framing.to_frame(net))[:, :4], net[:, :4])
    assert np.all((back[:, 4] >= -np.pi / 2) & (back[:, 4] < np.pi / 2))


def test_cornell_frame_centre_maps_to_network_centre():
    assert pytest.approx(0.7) == DEFAULT_SCALE
    frame = spot_frame(480, 640, 320, 240)
    net, framing = frame_to_input(frame, NET)
    assert net.shape == (NET, NET, 3) and net.dtype == np.uint8
    assert framing.scale == pytest.approx(DEFAULT_SCALE)
    centre = framing.to_net([[320.0, 240.0, 100.0, 50.0, 0.3]])[0]
    assert centre[:2] == pytest.approx([NET / 2, NET / 2])
    assert centre[2:4] == pytest.approx([70.0, 35.0])
    assert bright_centroid(net) == pytest.approx([NET / 2, NET / 2], abs=CENTROID_TOL)
    # the 640 x 480 frame at 0.7 is 448 x 336: it covers the whole input, no padding
    assert not np.any(np.all(net == PAD_VALUE, axis=2))


@pytest.mark.parametrize(("h", "w", "x", "y", "scale"), [
    (480, 640, 250, 200, DEFAULT_SCALE), (480, 640, 400, 300, DEFAULT_SCALE),
    (481, 641, 330, 180, DEFAULT_SCALE),
    (375, 501, 260, 150, 0.5), (101, 81, 40, 50, 1.0), (99, 151, 70, 40, 1.5),
])
def test_image_content_lands_where_to_net_says(h, w, x, y, scale):
    net, framing = frame_to_input(spot_frame(h, w, x, y), NET, scale=scale)
    want = framing.to_net([[x, y, 1.0, 1.0, 0.0]])[0, :2]
    assert bright_centroid(net) == pytest.approx(want, abs=CENTROID_TOL)
    back = framing.to_frame([[*bright_centroid(net), 1.0, 1.0, 0.0]])[0, :2]
    assert back == pytest.approx([x, y], abs=CENTROID_TOL / scale)


def test_small_frame_is_padded():
    frame = spot_frame(81, 101, 50, 40, radius=6)
    net, framing = frame_to_input(frame, NET, scale=1.0)
    assert (framing.offset_x, framing.offset_y) == ((NET - 101) // 2, (NET - 81) // 2)
    ox, oy = int(framing.offset_x), int(framing.offset_y)
    assert (ox, oy) == (framing.offset_x, framing.offset_y)  # whole pixels: image and rects agree
    assert np.array_equal(net[oy : oy + 81, ox : ox + 101], frame)
    pad = np.ones((NET, NET), bool)
    pad[oy : oy + 81, ox : ox + 101] = False
    assert np.all(net[pad] == PAD_VALUE)
    assert framing.to_net([[50.0, 40.0, 10.0, 5.0, 0.0]])[0, :2] == pytest.approx([ox + 50, oy + 40])


def test_large_frame_at_scale_one_is_centre_cropped():
    frame = np.random.default_rng(1).integers(0, 256, (300, 320, 3), dtype=np.uint8)
    net, framing = frame_to_input(frame, NET, scale=1.0)
    ox, oy = (320 - NET) // 2, (300 - NET) // 2
    assert (framing.offset_x, framing.offset_y) == (-ox, -oy)
    assert np.array_equal(net, frame[oy : oy + NET, ox : ox + NET])


def test_crop_at_network_size_passes_through():
    crop = np.random.default_rng(2).integers(0, 256, (NET, NET, 3), dtype=np.uint8)
    net, framing = frame_to_input(crop, NET, scale=1.0)
    assert np.array_equal(net, crop)
    assert framing == Framing(1.0, 0.0, 0.0)


def test_bad_inputs():
    with pytest.raises(ValueError, match="RGB"):
        frame_to_input(np.zeros((10, 10), np.uint8), NET)
    with pytest.raises(ValueError, match="scale"):
        frame_to_input(np.zeros((10, 10, 3), np.uint8), NET, scale=0.0)


def test_scale_for_shows_objects_at_the_training_size():
    assert scale_for(CORNELL_METRES_PER_PIXEL) == pytest.approx(DEFAULT_SCALE)  # a Cornell frame: as trained
    # a camera 0.30 m above the table (fx 579 px) sees 2.2x finer pixels: the frame is shrunk 2.2x more
    near = scale_for(0.30 / 579.41)
    assert near == pytest.approx(DEFAULT_SCALE * (0.30 / 579.41) / CORNELL_METRES_PER_PIXEL)
    assert 0.30 < near < 0.32
    assert scale_for(CORNELL_METRES_PER_PIXEL, object_scale=1.0) == pytest.approx(1.0)
    for bad in (0.0, -1e-3):
        with pytest.raises(ValueError, match="positive"):
            scale_for(bad)
