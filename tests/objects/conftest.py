"""Shared fixtures of the object-conditioned grasping tests: ONNX detectors of both layouts built with onnx.helper."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

from grasp.onnx_contract import OPSET


def _model(nodes, inputs, outputs, inits, meta: dict[str, str], path: Path) -> Path:
    graph = helper.make_graph(nodes, "detector", inputs, outputs, inits)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", OPSET)])
    model.ir_version = 8
    helper.set_model_props(model, meta)
    onnx.checker.check_model(model, full_check=True)
    onnx.save(model, str(path))
    return path


def build_ultralytics_model(path: Path, candidates: np.ndarray, names: list[str], size: int) -> Path:
    """A YOLOv8-layout ONNX model: input ``images`` [1, 3, S, S] (0..1), output ``output0`` [1, 4 + nc, A].

    The output is ``candidates`` (4 + nc, A) plus, on class 0 of anchor 0, the image's mean value
    (so a white frame scores 1 only when the input is scaled to 0..1).
    """
    c = candidates.astype(np.float32)[None]
    mask = np.zeros_like(c)
    mask[0, 4, 0] = 1.0
    nodes = [
        helper.make_node("ReduceMean", ["images"], ["mean"], keepdims=0),
        helper.make_node("Mul", ["mask", "mean"], ["bump"]),
        helper.make_node("Add", ["cands", "bump"], ["output0"]),
    ]
    inits = [numpy_helper.from_array(c, "cands"), numpy_helper.from_array(mask, "mask")]
    meta = {
        "names": repr(dict(enumerate(names))),
        "imgsz": json.dumps([size, size]),
        "task": "detect",
        "stride": "32",
        "description": "Ultralytics YOLOv8n model (test stand-in)",
    }
    return _model(
        nodes,
        [helper.make_tensor_value_info("images", TensorProto.FLOAT, [1, 3, size, size])],
        [helper.make_tensor_value_info("output0", TensorProto.FLOAT, [1, c.shape[1], c.shape[2]])],
        inits,
        meta,
        path,
    )


def build_grasp_layout_model(
    path: Path, boxes: np.ndarray, scores: np.ndarray, classes: list[str], size: int, extra: dict | None = None
) -> Path:
    """Our layout: input ``image`` [N, 3, S, S] (0..255), outputs ``boxes`` [N, K, 4], ``scores`` [N, K, C].

    Scores are the constants times the image mean / 255 (a white frame gives the constants); ``extra``:
    more metadata (e.g. ``conf_threshold``, ``object_scale``).
    """
    nodes = [
        helper.make_node("ReduceMean", ["image"], ["mean"], axes=[1, 2, 3], keepdims=1),  # N,1,1,1
        helper.make_node("Div", ["mean", "full"], ["level4"]),
        helper.make_node("Squeeze", ["level4", "ax"], ["level"]),  # N,1,1 after squeezing axis 3
        helper.make_node("Mul", ["s", "level"], ["scores"]),
        helper.make_node("Mul", ["level", "zero"], ["z"]),
        helper.make_node("Add", ["b", "z"], ["boxes"]),
    ]
    inits = [
        numpy_helper.from_array(boxes.astype(np.float32)[None], "b"),
        numpy_helper.from_array(scores.astype(np.float32)[None], "s"),
        numpy_helper.from_array(np.array(255.0, np.float32), "full"),
        numpy_helper.from_array(np.array([3], np.int64), "ax"),
        numpy_helper.from_array(np.array(0.0, np.float32), "zero"),
    ]
    meta = {"model_name": "objdet", "classes": json.dumps(classes), "input_size": str(size), **(extra or {})}
    k, c = scores.shape
    return _model(
        nodes,
        [helper.make_tensor_value_info("image", TensorProto.FLOAT, ["batch", 3, size, size])],
        [
            helper.make_tensor_value_info("boxes", TensorProto.FLOAT, ["batch", k, 4]),
            helper.make_tensor_value_info("scores", TensorProto.FLOAT, ["batch", k, c]),
        ],
        inits,
        meta,
        path,
    )
