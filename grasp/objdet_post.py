"""Object-detector ONNX models: pre-processing, output decoding and class-aware NMS (numpy + OpenCV).

Two output layouts are read (shared by the service, the sim benchmark and the tests):

* ``grasp`` (ours, ``export/objdet.py``): input ``image`` float32 [N, 3, S, S]
  RGB 0..255; outputs ``boxes`` [N, K, 4] (x0, y0, x1, y1 in input pixels) and
  ``scores`` [N, K, C] in [0, 1]; ``metadata_props`` ``model_name = "objdet"``,
  ``classes`` (JSON list), ``input_size``.
* ``ultralytics`` (YOLOv8 / YOLO11 ``export(format="onnx")``): input
  ``images`` float32 [N, 3, S, S] RGB 0..1, letterboxed with grey 114; one
  output [N, 4 + nc, A] whose rows are cx, cy, w, h (input pixels) and the nc
  class scores (already sigmoid); ``metadata_props`` ``names`` (a Python dict
  literal ``{0: 'person', ...}``) and ``imgsz``.

A detector whose metadata states its ``object_scale`` (our export: the
detector px per Cornell camera px it was trained at, as a grasp model's) sees a
frame at a physical scale: given the frame's grasp ``scale`` (network px per
frame px for a grasp model of ``object_scale`` g), the detector's is
``scale * object_scale / g`` (:meth:`DetectorInfo.frame_scale`), about the
frame's centre, cropped or padded grey (:func:`grasp.framing.frame_to_input`),
so tools reach it at the size it was trained on whatever the camera.  Without a
scale (or a stated ``object_scale``) frames are letterboxed into the square
input (scaled to fit, centred, padded with grey).  Boxes are mapped back to
frame pixels.  ``conf_threshold`` in the metadata is the detector's confidence
threshold (chosen on validation scenes; :data:`DEFAULT_CONF` without one);
``conf_thresholds`` (JSON ``{class: threshold}``, optional) overrides it per
class: a detection labelled C is kept iff its score >= C's threshold
(:meth:`DetectorInfo.conf_of`), so a request for C is "found" at C's.  ``nms``
(``class``, the default: boxes of different classes never suppress each other;
``agnostic``: one box per object, its best class -- candidates suppress
each other whatever their class, then each survivor is kept at its class's
threshold) is chosen with the thresholds.  No
torch; :class:`OnnxObjectDetector` imports onnxruntime when constructed.
"""

from __future__ import annotations

import ast
import json
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from grasp.framing import frame_to_input

LAYOUT_GRASP = "grasp"
LAYOUT_ULTRALYTICS = "ultralytics"
OBJDET_MODEL_NAME = "objdet"
OBJDET_OUTPUT_NAMES = ("boxes", "scores")  # the grasp layout's outputs (input: grasp.onnx_contract.INPUT_NAME)
PAD_VALUE = 114
ULTRALYTICS_INPUT_SCALE = 1.0 / 255.0
DEFAULT_CONF = 0.25  # detectors whose metadata has no conf_threshold
CONF_KEY, OBJECT_SCALE_KEY = "conf_threshold", "object_scale"  # detector metadata_props
CLASS_CONF_KEY = "conf_thresholds"  # metadata_props: JSON {class: threshold}; classes without one use CONF_KEY's
NMS_KEY, NMS_CLASS, NMS_AGNOSTIC = "nms", "class", "agnostic"  # metadata_props: which boxes suppress which
NMS_MODES = (NMS_CLASS, NMS_AGNOSTIC)
DEFAULT_IOU = 0.5
DEFAULT_MAX_DET = 50
BOX_COORDS = 4


@dataclass(frozen=True)
class Letterbox:
    """``input = scale * frame + (pad_x, pad_y)`` between frame and detector-input pixels."""

    scale: float
    pad_x: float
    pad_y: float

    def to_frame(self, boxes: np.ndarray) -> np.ndarray:
        """Input-pixel boxes (N, 4) xyxy -> frame pixels."""
        b = np.array(boxes, dtype=np.float64).reshape(-1, BOX_COORDS)
        b[:, [0, 2]] = (b[:, [0, 2]] - self.pad_x) / self.scale
        b[:, [1, 3]] = (b[:, [1, 3]] - self.pad_y) / self.scale
        return b


def letterbox(rgb: np.ndarray, size: int, pad: int = PAD_VALUE) -> tuple[np.ndarray, Letterbox]:
    """Fit an RGB frame (H, W, 3) uint8 into a ``size`` x ``size`` image, centred, padded grey."""
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ValueError(f"expected an RGB image (H, W, 3), got shape {rgb.shape}")
    h, w = rgb.shape[:2]
    scale = min(size / h, size / w)
    nw, nh = max(1, round(w * scale)), max(1, round(h * scale))
    img = rgb if (nw, nh) == (w, h) else cv2.resize(rgb, (nw, nh), interpolation=cv2.INTER_LINEAR)
    px, py = (size - nw) // 2, (size - nh) // 2
    out = np.full((size, size, 3), pad, dtype=np.uint8)
    out[py : py + nh, px : px + nw] = img
    return out, Letterbox(float(scale), float(px), float(py))


@dataclass(frozen=True)
class DetectorInfo:
    """What a detector ONNX file expects and gives: layout, input name / size / value scale, class names."""

    layout: str
    input_name: str
    input_size: int
    classes: tuple[str, ...]
    input_scale: float = 1.0  # multiply 0..255 RGB by this
    conf: float = DEFAULT_CONF  # confidence threshold: detections below it are not there
    object_scale: float | None = None  # detector px per Cornell camera px trained at (None: letterbox)
    class_conf: dict[str, float] = field(default_factory=dict)  # per-class thresholds overriding ``conf``
    nms: str = NMS_CLASS  # NMS_CLASS or NMS_AGNOSTIC (module docstring)

    @property
    def num_classes(self) -> int:
        return len(self.classes)

    def conf_of(self, name: str) -> float:
        """The confidence threshold of class ``name``: its own where the metadata states one, else ``conf``."""
        return self.class_conf.get(name, self.conf)

    def thresholds(self) -> np.ndarray:
        """The threshold of every class id (C,), for :func:`decode_outputs`."""
        return np.array([self.conf_of(c) for c in self.classes], dtype=np.float64)

    def frame_scale(self, grasp_scale: float | None, grasp_object_scale: float) -> float | None:
        """Detector px per frame px for a frame a grasp model of ``grasp_object_scale`` sees at
        ``grasp_scale`` (same metres per pixel for both); None (letterbox) without a stated object scale."""
        if grasp_scale is None or self.object_scale is None:
            return None
        return detector_frame_scale(grasp_scale, self.object_scale, grasp_object_scale)


def detector_frame_scale(grasp_scale: float, object_scale: float, grasp_object_scale: float) -> float:
    """Detector px per frame px for a detector trained at ``object_scale`` (detector px per Cornell px), where a
    grasp model trained at ``grasp_object_scale`` sees the frame at ``grasp_scale``: the same metres per pixel."""
    return float(grasp_scale) * float(object_scale) / float(grasp_object_scale)


def _ultralytics_names(text: str) -> tuple[str, ...]:
    names = ast.literal_eval(text)
    if isinstance(names, dict):
        return tuple(str(names[k]) for k in sorted(names, key=int))
    return tuple(str(n) for n in names)


def parse_class_conf(text: str | dict, classes: tuple[str, ...]) -> dict[str, float]:
    """Per-class thresholds from ``conf_thresholds`` metadata (JSON ``{class: threshold}``), checked: every
    class one of ``classes``, every threshold in [0, 1]."""
    raw = json.loads(text) if isinstance(text, str) else dict(text)
    if not isinstance(raw, dict):
        raise ValueError(f"{CLASS_CONF_KEY} must be a JSON object {{class: threshold}}, got {text!r}")
    out = {str(k): float(v) for k, v in raw.items()}
    unknown = sorted(set(out) - set(classes))
    if unknown:
        raise ValueError(f"{CLASS_CONF_KEY} names classes the detector has not: {unknown}")
    bad = {k: v for k, v in out.items() if not 0.0 <= v <= 1.0}
    if bad:
        raise ValueError(f"{CLASS_CONF_KEY} must be in [0, 1], got {bad}")
    return out


def detector_info(
    metadata: dict[str, str], input_name: str, input_shape: list, output_shapes: list[list]
) -> DetectorInfo:
    """Recognise the layout of a detector from its ONNX metadata and shapes.

    Raises ``ValueError`` for a model that is neither layout.
    """
    size_dim = input_shape[-1] if input_shape and isinstance(input_shape[-1], int) else None
    if metadata.get("model_name") == OBJDET_MODEL_NAME or "classes" in metadata:
        classes = tuple(json.loads(metadata["classes"]))
        size = int(metadata.get("input_size") or size_dim or 0)
        conf = float(metadata.get(CONF_KEY, DEFAULT_CONF))
        if not 0.0 <= conf <= 1.0:
            raise ValueError(f"{CONF_KEY} must be in [0, 1], got {conf}")
        scale = float(metadata[OBJECT_SCALE_KEY]) if OBJECT_SCALE_KEY in metadata else None
        if scale is not None and not scale > 0:
            raise ValueError(f"{OBJECT_SCALE_KEY} must be positive, got {scale}")
        class_conf = parse_class_conf(metadata.get(CLASS_CONF_KEY, "{}"), classes)
        nms_mode = metadata.get(NMS_KEY, NMS_CLASS)
        if nms_mode not in NMS_MODES:
            raise ValueError(f"{NMS_KEY} must be one of {NMS_MODES}, got {nms_mode!r}")
        return DetectorInfo(LAYOUT_GRASP, input_name, size, classes, 1.0, conf, scale, class_conf, nms_mode)
    if len(output_shapes) == 1 and len(output_shapes[0]) == 3:
        rows = output_shapes[0][1]
        if "names" in metadata:
            classes = _ultralytics_names(metadata["names"])
        elif isinstance(rows, int) and rows > BOX_COORDS:
            classes = tuple(f"class{i}" for i in range(rows - BOX_COORDS))
        else:
            raise ValueError("an Ultralytics-layout detector needs 'names' metadata or a static output shape")
        if isinstance(rows, int) and rows != BOX_COORDS + len(classes):
            raise ValueError(f"output has {rows} rows, expected 4 + {len(classes)} classes")
        size = size_dim
        if "imgsz" in metadata:
            size = int(ast.literal_eval(metadata["imgsz"])[-1])
        if not size:
            raise ValueError("cannot tell the detector's input size (no imgsz metadata, dynamic input)")
        return DetectorInfo(LAYOUT_ULTRALYTICS, input_name, int(size), classes, ULTRALYTICS_INPUT_SCALE)
    raise ValueError(
        "not a detector this project reads: expected our objdet export (boxes, scores + 'classes' metadata) "
        "or an Ultralytics YOLO export (one output [N, 4 + nc, A])"
    )


@dataclass(frozen=True)
class ObjectBoxes:
    """Object detections of one image: ``boxes (ndarray[N, 4])`` x0, y0, x1, y1, ``scores (N,)``, ``class_ids (N,)``.

    Sorted by score, highest first; ``classes`` names the class ids.
    """

    boxes: np.ndarray
    scores: np.ndarray
    class_ids: np.ndarray
    classes: tuple[str, ...] = ()

    def __len__(self) -> int:
        return int(self.scores.shape[0])

    @property
    def names(self) -> list[str]:
        return [self.classes[int(i)] if int(i) < len(self.classes) else str(int(i)) for i in self.class_ids]

    def of_class(self, name: str) -> ObjectBoxes:
        """Only the detections of class ``name``."""
        keep = np.array([n == name for n in self.names], dtype=bool).reshape(-1)
        return ObjectBoxes(self.boxes[keep], self.scores[keep], self.class_ids[keep], self.classes)

    def mapped(self, lb: Letterbox) -> ObjectBoxes:
        """The detections with boxes in frame pixels."""
        return ObjectBoxes(lb.to_frame(self.boxes), self.scores, self.class_ids, self.classes)

    def to_json(self) -> list[dict]:
        """[{"class", "box": [x0, y0, x1, y1], "score"}] in rank order."""
        return [
            {"class": n, "box": [float(v) for v in b], "score": float(s)}
            for n, b, s in zip(self.names, self.boxes, self.scores, strict=True)
        ]


def box_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """IoU (N, M) between boxes a (N, 4) and b (M, 4), xyxy."""
    a = np.asarray(a, dtype=np.float64).reshape(-1, BOX_COORDS)
    b = np.asarray(b, dtype=np.float64).reshape(-1, BOX_COORDS)
    ix0 = np.maximum(a[:, None, 0], b[None, :, 0])
    iy0 = np.maximum(a[:, None, 1], b[None, :, 1])
    ix1 = np.minimum(a[:, None, 2], b[None, :, 2])
    iy1 = np.minimum(a[:, None, 3], b[None, :, 3])
    inter = np.clip(ix1 - ix0, 0, None) * np.clip(iy1 - iy0, 0, None)
    area_a = np.clip(a[:, 2] - a[:, 0], 0, None) * np.clip(a[:, 3] - a[:, 1], 0, None)
    area_b = np.clip(b[:, 2] - b[:, 0], 0, None) * np.clip(b[:, 3] - b[:, 1], 0, None)
    union = area_a[:, None] + area_b[None, :] - inter
    return np.where(union > 0, inter / np.where(union > 0, union, 1), 0.0)


def nms(boxes: np.ndarray, scores: np.ndarray, iou: float, max_det: int = DEFAULT_MAX_DET) -> np.ndarray:
    """Greedy NMS: indices (<= max_det,) of kept boxes (N, 4) in descending score order."""
    order = np.argsort(-np.asarray(scores), kind="stable")
    keep: list[int] = []
    while order.size and len(keep) < max_det:
        i = int(order[0])
        keep.append(i)
        if order.size == 1:
            break
        overlap = box_iou(boxes[i : i + 1], boxes[order[1:]])[0]
        order = order[1:][overlap <= iou]
    return np.array(keep, dtype=np.int64)


def batched_nms(
    boxes: np.ndarray, scores: np.ndarray, class_ids: np.ndarray, iou: float, max_det: int = DEFAULT_MAX_DET
) -> np.ndarray:
    """Class-aware NMS (boxes of different classes never suppress each other): kept indices, best first."""
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, BOX_COORDS)
    if not boxes.shape[0]:
        return np.zeros(0, dtype=np.int64)
    offset = (np.abs(boxes).max() + 1.0) * 2
    shifted = boxes + (np.asarray(class_ids, dtype=np.float64) * offset)[:, None]
    return nms(shifted, scores, iou, max_det)


Conf = float | np.ndarray  # one threshold, or one per class id (C,)


def _select(
    boxes: np.ndarray, class_scores: np.ndarray, classes: tuple[str, ...], conf: Conf, iou: float, max_det: int,
    agnostic: bool = False,
) -> ObjectBoxes:
    """Best class per candidate, its class's confidence threshold (``conf``: one, or one per class), NMS:
    class-aware, or (``agnostic``) over all classes before each class's threshold.  Agnostic NMS starts at
    the lowest threshold: a lower box suppresses only lower ones, all below every threshold, so decoding at
    a lower ``conf`` and thresholding afterwards (the validation analysis) keeps the same boxes."""
    cls = np.argmax(class_scores, axis=1) if class_scores.shape[1] else np.zeros(len(boxes), np.int64)
    score = class_scores[np.arange(len(boxes)), cls] if len(boxes) else np.zeros(0, np.float32)
    threshold = np.asarray(conf, dtype=np.float64)[cls] if np.ndim(conf) else np.full(len(score), conf)
    if agnostic:
        floor = score >= float(np.min(threshold)) if len(score) else np.zeros(0, bool)
        boxes, score, cls, threshold = boxes[floor], score[floor], cls[floor], threshold[floor]
        keep = nms(boxes.reshape(-1, BOX_COORDS), score, iou, len(score))
        keep = keep[score[keep] >= threshold[keep]][:max_det]
    else:
        ok = score >= threshold
        boxes, score, cls = boxes[ok], score[ok], cls[ok]
        keep = batched_nms(boxes, score, cls, iou, max_det)
    return ObjectBoxes(
        boxes[keep].astype(np.float64).reshape(-1, BOX_COORDS),
        score[keep].astype(np.float64),
        cls[keep].astype(np.int64),
        classes,
    )


def decode_grasp_layout(
    boxes: np.ndarray,
    scores: np.ndarray,
    classes: tuple[str, ...] = (),
    conf: Conf = DEFAULT_CONF,
    iou: float = DEFAULT_IOU,
    max_det: int = DEFAULT_MAX_DET,
    agnostic: bool = False,
) -> ObjectBoxes:
    """Our layout for one image: boxes (K, 4) xyxy input px, scores (K, C) -> detections in input px."""
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, BOX_COORDS)
    scores = np.asarray(scores, dtype=np.float64)
    scores = scores.reshape(boxes.shape[0], scores.shape[-1] if scores.ndim == 2 else -1)
    return _select(boxes, scores, tuple(classes), conf, iou, max_det, agnostic)


def decode_ultralytics(
    output: np.ndarray,
    classes: tuple[str, ...] = (),
    conf: Conf = DEFAULT_CONF,
    iou: float = DEFAULT_IOU,
    max_det: int = DEFAULT_MAX_DET,
    agnostic: bool = False,
) -> ObjectBoxes:
    """Ultralytics YOLOv8 layout for one image: output (4 + nc, A) or (1, 4 + nc, A) -> detections in input px."""
    out = np.asarray(output, dtype=np.float64)
    if out.ndim == 3:
        if out.shape[0] != 1:
            raise ValueError("decode one image at a time: output must be (1, 4 + nc, A)")
        out = out[0]
    if out.ndim != 2 or out.shape[0] <= BOX_COORDS:
        raise ValueError(f"expected an output (4 + nc, A), got {out.shape}")
    cx, cy, w, h = out[:BOX_COORDS]
    boxes = np.stack([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2], axis=1)
    return _select(boxes, out[BOX_COORDS:].T, tuple(classes), conf, iou, max_det, agnostic)


def detector_image(rgb: np.ndarray, size: int, scale: float | None = None) -> tuple[np.ndarray, Letterbox]:
    """An RGB frame (H, W, 3) uint8 -> the ``size`` x ``size`` detector image and its mapping: at ``scale``
    detector px per frame px about the centre (cropped / padded grey), or letterboxed when ``scale`` is None."""
    if scale is None:
        return letterbox(rgb, size)
    img, framing = frame_to_input(rgb, size, scale)
    return img, Letterbox(framing.scale, framing.offset_x, framing.offset_y)


def to_input(rgb: np.ndarray, info: DetectorInfo, scale: float | None = None) -> tuple[np.ndarray, Letterbox]:
    """An RGB frame (H, W, 3) uint8 -> the detector's input float32 [1, 3, S, S] and the mapping
    (:func:`detector_image`; ``scale``: detector px per frame px, None: letterbox)."""
    img, lb = detector_image(rgb, info.input_size, scale)
    x = img.astype(np.float32).transpose(2, 0, 1)[None]
    if info.input_scale != 1.0:
        x = x * np.float32(info.input_scale)
    return np.ascontiguousarray(x), lb


def decode_outputs(
    outputs: dict[str, np.ndarray],
    info: DetectorInfo,
    index: int = 0,
    conf: Conf | None = None,
    iou: float = DEFAULT_IOU,
    max_det: int = DEFAULT_MAX_DET,
) -> ObjectBoxes:
    """Decode image ``index`` of a batch of session outputs (name -> array), in detector-input pixels
    (``conf`` None: the detector's thresholds, each class its own, :meth:`DetectorInfo.thresholds`; NMS by
    ``info.nms``)."""
    conf = info.thresholds() if conf is None else conf
    if info.layout == LAYOUT_GRASP:
        boxes, scores = (outputs[name][index] for name in OBJDET_OUTPUT_NAMES)
        return decode_grasp_layout(boxes, scores, info.classes, conf, iou, max_det, info.nms == NMS_AGNOSTIC)
    (out,) = outputs.values()
    return decode_ultralytics(out[index], info.classes, conf, iou, max_det, info.nms == NMS_AGNOSTIC)


class OnnxObjectDetector:
    """An ONNX detector of either layout on onnxruntime's CPU provider: ``detect(rgb)`` -> frame-pixel boxes."""

    def __init__(self, path: str | Path, threads: int = 1) -> None:
        from grasp.onnx_contract import open_session

        self.path = Path(path)
        self.session = open_session(path, intra_op_threads=threads, spinning=True)
        inp = self.session.get_inputs()[0]
        self.metadata = dict(self.session.get_modelmeta().custom_metadata_map)
        self.output_names = [o.name for o in self.session.get_outputs()]
        self.info = detector_info(
            self.metadata, inp.name, list(inp.shape), [list(o.shape) for o in self.session.get_outputs()]
        )

    @property
    def classes(self) -> tuple[str, ...]:
        return self.info.classes

    def detect(
        self,
        rgb: np.ndarray,
        conf: Conf | None = None,
        iou: float = DEFAULT_IOU,
        max_det: int = DEFAULT_MAX_DET,
        scale: float | None = None,
    ) -> ObjectBoxes:
        """Object boxes (frame pixels) in an RGB frame (H, W, 3) uint8; ``conf`` None: the detector's thresholds;
        ``scale``: detector px per frame px (:meth:`DetectorInfo.frame_scale`), None: letterbox."""
        x, lb = to_input(rgb, self.info, scale)
        outs = self.session.run(self.output_names, {self.info.input_name: x})
        return decode_outputs(dict(zip(self.output_names, outs, strict=True)), self.info, 0, conf, iou, max_det).mapped(
            lb
        )
