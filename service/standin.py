"""Untrained stand-in models that follow the ONNX model contract, for tests and benchmarks.

The trained models ship in ``models/`` (listed in its ``manifest.json``, put there by ``grasp.manifest.ship``);
a folder of stand-ins has no manifest, so the service serves each ``*.onnx`` in it.  Where the trained ones are
absent, or where a test needs a model of a given cost, this module writes small
convolutional graphs with random weights that honour the same contract:

* input ``image``: float32 [N, 3, S, S], RGB 0..255 (normalisation inside the graph);
* outputs ``rects`` float32 [N, K, 5] (network pixels, geometry convention) and
  ``scores`` float32 [N, K] in [0, 1]; K = anchors x grid cells (multi) or 1 (single);
* ``metadata_props``: model_name, model_version, input_size, object_scale, mean,
  std, anchors, config, val_accuracy.

Needs the ``onnx`` package (dev extra); the server never imports this module.
Usage: ``python -m service.standin OUT_DIR [--width 16] [--depth 0]``.
"""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from grasp.onnx_contract import OPSET

INPUT_SIZE = 224
OBJECT_SCALE = 224.0 / 320.0
MEAN = (0.485, 0.456, 0.406)
STD = (0.229, 0.224, 0.225)
IR_VERSION = 9  # what onnxruntime >= 1.18 reads
STRIDE = 16  # four stride-2 convolutions
N_ANCHORS = 3
ANCHOR_WIDTH = 40.0  # network pixels
ANCHOR_HEIGHT = 20.0
LOG_SIZE_CLIP = 1.5  # |log(w / anchor_w)| bound
SCORE_SPREAD = 1.0  # std scale of the score logits: a visible spread of scores
STANDIN_VERSION = "standin-untrained-1"


@dataclass(frozen=True)
class StandinConfig:
    """Shape and cost of a stand-in: ``width`` channels, ``depth`` extra convs at 1/2 resolution."""

    width: int = 16
    depth: int = 0
    seed: int = 0


def _anchor_angles() -> np.ndarray:
    """Anchor angles (A,) evenly covering [-pi/2, pi/2)."""
    return -math.pi / 2 + (np.arange(N_ANCHORS) + 0.5) * math.pi / N_ANCHORS


class _Graph:
    """Accumulates ONNX nodes and initialisers with unique names."""

    def __init__(self, seed: int) -> None:
        self.nodes: list = []
        self.inits: list = []
        self.rng = np.random.default_rng(seed)
        self._n = 0

    def name(self, stem: str) -> str:
        self._n += 1
        return f"{stem}_{self._n}"

    def const(self, value: np.ndarray, stem: str = "c") -> str:
        from onnx import numpy_helper

        name = self.name(stem)
        self.inits.append(numpy_helper.from_array(np.asarray(value), name))
        return name

    def op(self, op_type: str, inputs: list[str], n_out: int = 1, out: str | None = None,
           **attrs) -> list[str]:
        from onnx import helper

        outs = [out] if out else [self.name(op_type.lower()) for _ in range(n_out)]
        self.nodes.append(helper.make_node(op_type, inputs, outs, **attrs))
        return outs

    def conv(self, x: str, c_in: int, c_out: int, k: int, stride: int, relu: bool = True,
             gain: float | None = None) -> str:
        std = gain if gain is not None else math.sqrt(2.0 / (c_in * k * k))
        w = self.const(self.rng.normal(0.0, std, (c_out, c_in, k, k)).astype(np.float32), "w")
        b = self.const(np.zeros(c_out, np.float32), "b")
        (y,) = self.op("Conv", [x, w, b], kernel_shape=[k, k], strides=[stride, stride],
                       pads=[k // 2] * 4)
        return self.op("Relu", [y])[0] if relu else y


def _decode(g: _Graph, raw: str, k: int, centres: np.ndarray, spread: float, anchors: np.ndarray) -> None:
    """Raw head outputs [N, K, 6] -> graph outputs ``rects`` [N, K, 5] and ``scores`` [N, K].

    Args:
        centres (ndarray[K, 2]): cell centres in network pixels.
        spread: how far (pixels) a centre may move from its cell centre.
        anchors (ndarray[K, 3]): anchor width, height, angle.
    """
    parts = g.op("Split", [raw, g.const(np.ones(6, np.int64))], n_out=6, axis=2)
    tx, ty, tw, th, tt, ts = parts

    def col(values: np.ndarray) -> str:
        return g.const(values.reshape(1, k, 1).astype(np.float32))

    def tanh_scaled(t: str, scale: float) -> str:
        return g.op("Mul", [g.op("Tanh", [t])[0], g.const(np.float32(scale))])[0]

    cx = g.op("Add", [col(centres[:, 0]), tanh_scaled(tx, spread)])[0]
    cy = g.op("Add", [col(centres[:, 1]), tanh_scaled(ty, spread)])[0]
    lo, hi = g.const(np.float32(-LOG_SIZE_CLIP)), g.const(np.float32(LOG_SIZE_CLIP))
    w = g.op("Mul", [col(anchors[:, 0]), g.op("Exp", [g.op("Clip", [tw, lo, hi])[0]])[0]])[0]
    h = g.op("Mul", [col(anchors[:, 1]), g.op("Exp", [g.op("Clip", [th, lo, hi])[0]])[0]])[0]
    half_bin = 0.499 * math.pi / N_ANCHORS  # stays inside the anchor's bin: theta in [-pi/2, pi/2)
    theta = g.op("Add", [col(anchors[:, 2]), tanh_scaled(tt, half_bin)])[0]
    g.op("Concat", [cx, cy, w, h, theta], out="rects", axis=2)
    g.op("Sigmoid", [g.op("Squeeze", [ts, g.const(np.array([2], np.int64))])[0]], out="scores")


def build_standin(kind: str, config: StandinConfig = StandinConfig()):
    """An untrained contract-conforming ``onnx.ModelProto``; ``kind`` is "multigrasp" or "singlegrasp"."""
    from onnx import TensorProto, checker, helper

    if kind not in ("multigrasp", "singlegrasp"):
        raise ValueError(f"unknown stand-in kind {kind!r}")
    g = _Graph(config.seed)
    mean = g.const((np.array(MEAN, np.float32) * 255).reshape(1, 3, 1, 1))
    std = g.const((np.array(STD, np.float32) * 255).reshape(1, 3, 1, 1))
    x = g.op("Div", [g.op("Sub", ["image", mean])[0], std])[0]
    c = config.width
    x = g.conv(x, 3, c, 3, 2)
    for _ in range(config.depth):
        x = g.conv(x, c, c, 3, 1)
    x = g.conv(x, c, 2 * c, 3, 2)
    x = g.conv(x, 2 * c, 2 * c, 3, 2)
    x = g.conv(x, 2 * c, 4 * c, 3, 2)
    head_gain = SCORE_SPREAD / math.sqrt(4 * c)
    angles = _anchor_angles()
    if kind == "multigrasp":
        grid = INPUT_SIZE // STRIDE
        k = N_ANCHORS * grid * grid
        y = g.conv(x, 4 * c, N_ANCHORS * 6, 1, 1, relu=False, gain=head_gain)
        y = g.op("Reshape", [y, g.const(np.array([0, N_ANCHORS, 6, grid * grid], np.int64))])[0]
        y = g.op("Transpose", [y], perm=[0, 1, 3, 2])[0]
        raw = g.op("Reshape", [y, g.const(np.array([0, k, 6], np.int64))])[0]
        gy, gx = np.divmod(np.arange(grid * grid), grid)
        cell = (np.stack([gx, gy], axis=1) + 0.5) * STRIDE
        centres = np.tile(cell, (N_ANCHORS, 1))
        anchors = np.column_stack([np.full(k, ANCHOR_WIDTH), np.full(k, ANCHOR_HEIGHT),
                                   np.repeat(angles, grid * grid)])
        _decode(g, raw, k, centres, STRIDE, anchors)
    else:
        k = 1
        y = g.op("GlobalAveragePool", [x])[0]
        y = g.conv(y, 4 * c, 6, 1, 1, relu=False, gain=head_gain)
        raw = g.op("Reshape", [y, g.const(np.array([0, 1, 6], np.int64))])[0]
        centres = np.array([[INPUT_SIZE / 2, INPUT_SIZE / 2]])
        anchors = np.array([[ANCHOR_WIDTH, ANCHOR_HEIGHT, 0.0]])
        _decode(g, raw, k, centres, INPUT_SIZE / 4, anchors)
    graph = helper.make_graph(
        g.nodes, kind, [helper.make_tensor_value_info("image", TensorProto.FLOAT, ["N", 3, INPUT_SIZE,
                                                                                     INPUT_SIZE])],
        [helper.make_tensor_value_info("rects", TensorProto.FLOAT, ["N", k, 5]),
         helper.make_tensor_value_info("scores", TensorProto.FLOAT, ["N", k])],
        initializer=g.inits,
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", OPSET)],
                              producer_name="service.standin")
    model.ir_version = IR_VERSION
    anchor_list = [[ANCHOR_WIDTH, ANCHOR_HEIGHT, float(a)] for a in angles]
    helper.set_model_props(model, {
        "model_name": kind,
        "model_version": STANDIN_VERSION,
        "input_size": str(INPUT_SIZE),
        "object_scale": str(OBJECT_SCALE),
        "mean": json.dumps(list(MEAN)),
        "std": json.dumps(list(STD)),
        "anchors": json.dumps(anchor_list if kind == "multigrasp" else anchor_list[:0]),
        "config": json.dumps({"standin": True, **asdict(config)}),
        "val_accuracy": "nan",
    })
    checker.check_model(model)
    return model


def write_standin_models(out_dir: Path, config: StandinConfig = StandinConfig()) -> list[Path]:
    """Write ``multigrasp.onnx`` and ``singlegrasp.onnx`` stand-ins into ``out_dir``."""
    import onnx

    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for kind in ("multigrasp", "singlegrasp"):
        path = out_dir / f"{kind}.onnx"
        onnx.save(build_standin(kind, config), path)
        paths.append(path)
    return paths


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out_dir", type=Path)
    parser.add_argument("--width", type=int, default=StandinConfig.width)
    parser.add_argument("--depth", type=int, default=StandinConfig.depth)
    parser.add_argument("--seed", type=int, default=StandinConfig.seed)
    args = parser.parse_args(argv)
    for path in write_standin_models(args.out_dir, StandinConfig(args.width, args.depth, args.seed)):
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
