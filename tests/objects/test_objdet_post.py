"""Decoding of both detector layouts (real onnxruntime sessions on onnx.helper models), letterbox, NMS."""

from __future__ import annotations

import numpy as np
import pytest

from grasp.objdet_post import (
    DEFAULT_CONF,
    LAYOUT_GRASP,
    LAYOUT_ULTRALYTICS,
    OnnxObjectDetector,
    batched_nms,
    box_iou,
    decode_grasp_layout,
    decode_ultralytics,
    detector_image,
    detector_info,
    letterbox,
    nms,
)
from tests.objects.conftest import build_grasp_layout_model, build_ultralytics_model

SIZE = 160
NAMES = ["hammer", "pliers", "wrench"]


def _cands() -> np.ndarray:
    """(4 + 3, 4) candidates: cx, cy, w, h rows then class scores."""
    c = np.zeros((4 + len(NAMES), 4))
    c[:4, 0] = [80, 80, 40, 20]  # anchor 0: hammer, score = image mean (set by the model)
    c[:4, 1] = [82, 80, 40, 20]  # overlaps anchor 0, pliers 0.9: other class, survives NMS
    c[4 + 1, 1] = 0.9
    c[:4, 2] = [84, 81, 40, 20]  # overlaps anchor 1, pliers 0.6: suppressed
    c[4 + 1, 2] = 0.6
    c[:4, 3] = [20, 20, 10, 10]  # below the threshold
    c[4 + 2, 3] = 0.1
    return c


def test_ultralytics_layout_decoded_through_onnxruntime(tmp_path):
    path = build_ultralytics_model(tmp_path / "yolov8n.onnx", _cands(), NAMES, SIZE)
    det = OnnxObjectDetector(path)
    assert det.info.layout == LAYOUT_ULTRALYTICS
    assert det.classes == tuple(NAMES)
    assert det.info.input_size == SIZE
    frame = np.full((240, 320, 3), 255, np.uint8)  # letterboxed: scale 0.5, 20 px grey bands
    out = det.detect(frame, conf=0.25, iou=0.5)
    assert out.names == ["pliers", "hammer"]
    expected_mean = (SIZE * 120 * 255 + SIZE * 40 * 114) / (SIZE * SIZE) / 255  # 0..1 input scaling
    np.testing.assert_allclose(out.scores, [0.9, expected_mean], atol=1e-4)
    # input px (cx 80, cy 80, 40 x 20) -> frame: (x - 0) / 0.5, (y - 20) / 0.5
    np.testing.assert_allclose(out.boxes[1], [120, 100, 200, 140], atol=1e-4)
    np.testing.assert_allclose(out.boxes[0], [124, 100, 204, 140], atol=1e-4)


def test_grasp_layout_decoded_through_onnxruntime(tmp_path):
    boxes = np.array([[10, 10, 50, 50], [12, 10, 52, 50], [100, 100, 120, 140]], float)
    scores = np.array([[0.9, 0.1], [0.8, 0.1], [0.05, 0.7]])
    path = build_grasp_layout_model(tmp_path / "objdet.onnx", boxes, scores, ["a", "b"], SIZE)
    det = OnnxObjectDetector(path)
    assert det.info.layout == LAYOUT_GRASP and det.classes == ("a", "b")
    out = det.detect(np.full((SIZE * 2, SIZE * 2, 3), 255, np.uint8), conf=0.25)
    assert out.names == ["a", "b"]
    np.testing.assert_allclose(out.scores, [0.9, 0.7], atol=1e-5)
    np.testing.assert_allclose(out.boxes, [[20, 20, 100, 100], [200, 200, 240, 280]], atol=1e-4)
    dark = det.detect(np.zeros((SIZE, SIZE, 3), np.uint8), conf=0.25)
    assert len(dark) == 0


def test_decode_ultralytics_batch_of_one_and_errors():
    out = decode_ultralytics(_cands()[None], tuple(NAMES), conf=0.5)
    assert out.names == ["pliers"]
    with pytest.raises(ValueError, match="one image"):
        decode_ultralytics(np.zeros((2, 7, 4)), tuple(NAMES))
    with pytest.raises(ValueError, match="expected an output"):
        decode_ultralytics(np.zeros((4, 10)))


def test_decode_grasp_layout_max_det_and_empty():
    rng = np.random.default_rng(0)
    xy = rng.uniform(0, 200, (30, 2))
    boxes = np.concatenate([xy, xy + 10], axis=1)
    scores = rng.uniform(0.5, 1, (30, 2))
    out = decode_grasp_layout(boxes, scores, ("a", "b"), conf=0.0, iou=0.99, max_det=5)
    assert len(out) == 5 and np.all(np.diff(out.scores) <= 0)
    empty = decode_grasp_layout(np.zeros((0, 4)), np.zeros((0, 2)), ("a", "b"))
    assert len(empty) == 0 and empty.boxes.shape == (0, 4)


def test_nms_is_class_aware():
    boxes = np.array([[0, 0, 10, 10], [1, 0, 11, 10], [1, 1, 11, 11], [50, 50, 60, 60]], float)
    scores = np.array([0.9, 0.8, 0.7, 0.6])
    assert nms(boxes, scores, 0.5).tolist() == [0, 3]
    assert batched_nms(boxes, scores, np.array([0, 1, 0, 0]), 0.5).tolist() == [0, 1, 3]
    assert batched_nms(np.zeros((0, 4)), np.zeros(0), np.zeros(0), 0.5).size == 0


def test_box_iou_values():
    iou = box_iou(np.array([[0, 0, 10, 10]]), np.array([[5, 0, 15, 10], [20, 20, 30, 30], [0, 0, 10, 10]]))
    np.testing.assert_allclose(iou, [[50 / 150, 0.0, 1.0]])


def test_letterbox_portrait_frame():
    img, lb = letterbox(np.zeros((200, 100, 3), np.uint8), 100)
    assert img.shape == (100, 100, 3) and lb.scale == 0.5 and (lb.pad_x, lb.pad_y) == (25, 0)
    assert img[0, 0, 0] == 114 and img[0, 50, 0] == 0
    np.testing.assert_allclose(lb.to_frame(np.array([[25, 0, 75, 100]])), [[0, 0, 100, 200]])


def test_detector_info_recognises_or_refuses():
    assert detector_info({}, "images", [1, 3, 64, 64], [[1, 6, 84]]).classes == ("class0", "class1")
    with pytest.raises(ValueError, match="not a detector"):
        detector_info({}, "image", [1, 3, 224, 224], [[1, 10, 5], [1, 10]])
    with pytest.raises(ValueError, match="rows"):
        detector_info({"names": "{0: 'a'}"}, "images", [1, 3, 64, 64], [[1, 7, 84]])


def test_threshold_and_object_scale_come_from_the_metadata():
    meta = {"model_name": "objdet", "classes": '["a"]', "input_size": "64"}
    plain = detector_info(meta, "image", [1, 3, 64, 64], [[1, 9, 4], [1, 9, 1]])
    assert plain.conf == DEFAULT_CONF and plain.object_scale is None
    assert plain.frame_scale(0.31, 0.7) is None  # no stated scale: letterboxed
    info = detector_info({**meta, "conf_threshold": "0.42", "object_scale": "0.35"}, "image", [1, 3, 64, 64], [])
    assert info.conf == 0.42 and info.object_scale == 0.35
    assert info.frame_scale(0.31, 0.7) == pytest.approx(0.155)  # same metres per pixel as the grasp net's
    assert info.frame_scale(None, 0.7) is None
    for bad in ({"conf_threshold": "1.5"}, {"object_scale": "0"}):
        with pytest.raises(ValueError):
            detector_info({**meta, **bad}, "image", [1, 3, 64, 64], [])


def test_detector_image_at_a_physical_scale():
    frame = np.full((240, 320, 3), 255, np.uint8)
    img, lb = detector_image(frame, 160, 0.25)  # 80 x 60 frame pixels' worth in the centre, grey around
    assert img.shape == (160, 160, 3) and lb.scale == 0.25 and (lb.pad_x, lb.pad_y) == (40, 50)
    assert img[80, 80, 0] == 255 and img[10, 10, 0] == 114 and img[45, 80, 0] == 114
    np.testing.assert_allclose(lb.to_frame(np.array([[40, 50, 120, 110]])), [[0, 0, 320, 240]])
    same, lb2 = detector_image(frame, 160)  # no scale: the letterbox
    assert lb2 == letterbox(frame, 160)[1] and np.array_equal(same, letterbox(frame, 160)[0])


def test_the_detectors_threshold_is_its_default(tmp_path):
    boxes = np.array([[10, 10, 50, 50], [100, 100, 120, 140]], float)
    scores = np.array([[0.9, 0.1], [0.05, 0.7]])
    path = build_grasp_layout_model(tmp_path / "objdet.onnx", boxes, scores, ["a", "b"], SIZE,
                                    {"conf_threshold": "0.8"})
    det = OnnxObjectDetector(path)
    white = np.full((SIZE, SIZE, 3), 255, np.uint8)
    assert det.detect(white).names == ["a"]  # b (0.7) is below the detector's 0.8
    assert det.detect(white, conf=0.5).names == ["a", "b"]


def test_per_class_thresholds_come_from_the_metadata(tmp_path):
    boxes = np.array([[10, 10, 50, 50], [100, 100, 120, 140], [60, 10, 90, 40]], float)
    scores = np.array([[0.6, 0.1, 0.0], [0.05, 0.7, 0.0], [0.0, 0.0, 0.75]])
    # global 0.8; a at 0.55 (its 0.6 is kept although below the global), b at 0.72 (its 0.7 is not), c global
    path = build_grasp_layout_model(tmp_path / "objdet.onnx", boxes, scores, ["a", "b", "c"], SIZE,
                                    {"conf_threshold": "0.8", "conf_thresholds": '{"a": 0.55, "b": 0.72}'})
    det = OnnxObjectDetector(path)
    assert det.info.conf == 0.8 and det.info.class_conf == {"a": 0.55, "b": 0.72}
    assert [det.info.conf_of(c) for c in "abc"] == [0.55, 0.72, 0.8]
    white = np.full((SIZE, SIZE, 3), 255, np.uint8)
    assert det.detect(white).names == ["a"]
    assert det.detect(white, conf=0.5).names == ["c", "b", "a"]  # an explicit threshold overrides them all
    meta = {"model_name": "objdet", "classes": '["a", "b"]', "input_size": "64"}
    assert detector_info(meta, "image", [1, 3, 64, 64], []).class_conf == {}
    for bad, words in (('{"z": 0.5}', "has not"), ('{"a": 1.5}', r"\[0, 1\]"), ("[0.5]", "JSON object")):
        with pytest.raises(ValueError, match=words):
            detector_info({**meta, "conf_thresholds": bad}, "image", [1, 3, 64, 64], [])


def test_agnostic_nms_keeps_one_box_per_object(tmp_path):
    # a hammer (0.9) with a weaker "wrench" reading (0.3) on the same box; a lone wrench (0.4) elsewhere;
    # a "pliers" 0.5 box, below its own 0.6, over the lone wrench: it still suppresses it (validated as such)
    boxes = np.array([[10, 10, 60, 40], [12, 10, 62, 41], [100, 100, 140, 120], [101, 100, 141, 121]], float)
    scores = np.array([[0.9, 0, 0], [0, 0, 0.3], [0, 0, 0.4], [0, 0.5, 0]])
    meta = {"conf_threshold": "0.2", "conf_thresholds": '{"pliers": 0.6}'}
    aware = OnnxObjectDetector(build_grasp_layout_model(tmp_path / "a.onnx", boxes, scores, NAMES, SIZE, meta))
    agnostic = OnnxObjectDetector(
        build_grasp_layout_model(tmp_path / "b.onnx", boxes, scores, NAMES, SIZE, {**meta, "nms": "agnostic"}))
    assert aware.info.nms == "class" and agnostic.info.nms == "agnostic"
    white = np.full((SIZE, SIZE, 3), 255, np.uint8)
    assert aware.detect(white).names == ["hammer", "wrench", "wrench"]
    assert agnostic.detect(white).names == ["hammer"]
    # a lower explicit threshold keeps the same boxes above the detector's own (the validation analysis)
    low = agnostic.detect(white, conf=0.01)
    assert low.names == ["hammer", "pliers"]
    kept = low.scores >= agnostic.info.thresholds()[low.class_ids]
    assert [n for n, k in zip(low.names, kept, strict=True) if k] == agnostic.detect(white).names
    with pytest.raises(ValueError, match="nms"):
        detector_info({"model_name": "objdet", "classes": '["a"]', "nms": "sometimes"}, "image", [1, 3, 64, 64], [])
