"""An exported ONNX grasp model as an NVIDIA Triton model repository, for GPU fleets.

Writes ``REPO/<model_name>/config.pbtxt`` and ``REPO/<model_name>/<version>/model.onnx``
(version: the model's ``model_version`` when it is a positive integer, else 1).
The config names the onnxruntime backend, the contract's tensors with their exact
dimensions (read from a dry run of the model, since the graph may leave some
symbolic) and, when the batch dimension is dynamic, Triton's dynamic batcher:
on a GPU batching pays, unlike on the small CPUs the Python service targets.
A model with a fixed batch gets ``max_batch_size: 0`` and no batcher.

Triton's own pre/post-processing is not configured: a client sends float32 RGB
0..255 images [N, 3, S, S] (normalisation is in the graph) and ranks the ``rects``
[N, K, 5] / ``scores`` [N, K] outputs with ``grasp.postprocess.rank_grasps``.

Usage: ``grasp export CKPT --out m.onnx --triton DIR``, or for an existing ONNX file
``python -m export.triton $(python -m grasp.manifest path) DIR``.
"""

from __future__ import annotations

import argparse
import json
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from grasp.onnx_contract import INPUT_NAME, OUTPUT_NAMES, open_session

PLATFORM = "onnxruntime_onnx"
MODEL_FILE = "model.onnx"
CONFIG_FILE = "config.pbtxt"
DEFAULT_VERSION = 1
DRY_RUN_BATCH = 2  # a batch > 1 shows whether outputs follow the batch dimension
ONNX_TO_TRITON = {"tensor(float)": "TYPE_FP32", "tensor(float16)": "TYPE_FP16", "tensor(double)": "TYPE_FP64",
                  "tensor(uint8)": "TYPE_UINT8", "tensor(int8)": "TYPE_INT8", "tensor(int32)": "TYPE_INT32",
                  "tensor(int64)": "TYPE_INT64", "tensor(bool)": "TYPE_BOOL"}


@dataclass(frozen=True)
class TritonOptions:
    """Batching and placement.  Delay in microseconds; ``instance_kind`` KIND_GPU or KIND_CPU."""

    max_batch_size: int = 32
    preferred_batch_sizes: tuple[int, ...] = (8, 16, 32)
    max_queue_delay_us: int = 2000
    instance_count: int = 1
    instance_kind: str = "KIND_GPU"


@dataclass(frozen=True)
class Tensor:
    name: str
    data_type: str
    dims: tuple[int, ...]  # without the batch dimension when the model batches


@dataclass(frozen=True)
class TritonModel:
    """What was written: the model folder, its version and the config's facts."""

    path: Path
    name: str
    version: int
    max_batch_size: int
    inputs: tuple[Tensor, ...]
    outputs: tuple[Tensor, ...]

    def to_dict(self) -> dict:
        return {"path": str(self.path), "name": self.name, "version": self.version,
                "max_batch_size": self.max_batch_size,
                "inputs": [vars(t) for t in self.inputs], "outputs": [vars(t) for t in self.outputs]}


def _is_static(dim: object) -> bool:
    return isinstance(dim, int) and dim > 0


def _version(meta: dict[str, str]) -> int:
    v = meta.get("model_version", "")
    return int(v) if v.isdigit() and int(v) > 0 else DEFAULT_VERSION


def inspect_model(onnx_path: Path) -> tuple[dict[str, str], bool, tuple[Tensor, ...], tuple[Tensor, ...]]:
    """Metadata, whether the batch is dynamic, and the tensors with exact dims (per image when batched)."""
    sess = open_session(onnx_path)
    meta = dict(sess.get_modelmeta().custom_metadata_map)
    (inp,) = sess.get_inputs()
    if inp.name != INPUT_NAME:
        raise ValueError(f"{onnx_path}: input {inp.name!r} is not {INPUT_NAME!r} (the ONNX model contract)")
    outs = {o.name: o for o in sess.get_outputs()}
    if not set(OUTPUT_NAMES) <= set(outs):
        raise ValueError(f"{onnx_path}: outputs {sorted(outs)} lack {OUTPUT_NAMES}")
    size = int(meta.get("input_size", 0))
    per_image = [d if _is_static(d) else size for d in inp.shape[1:]]
    if not all(_is_static(d) for d in per_image):
        raise ValueError(f"{onnx_path}: input shape {inp.shape} has unknown dimensions and no input_size metadata")
    batched = not _is_static(inp.shape[0])
    batch = DRY_RUN_BATCH if batched else inp.shape[0]
    results = sess.run(list(OUTPUT_NAMES), {INPUT_NAME: np.zeros((batch, *per_image), np.float32)})
    outputs = []
    for name, value in zip(OUTPUT_NAMES, results, strict=True):
        if batched and value.shape[0] != batch:
            raise ValueError(f"{onnx_path}: output {name} has batch {value.shape[0]} for an input batch of {batch}")
        outputs.append(Tensor(name, ONNX_TO_TRITON[outs[name].type],
                              tuple(value.shape[1:]) if batched else tuple(value.shape)))
    dims = tuple(per_image) if batched else (inp.shape[0], *per_image)
    inputs = (Tensor(INPUT_NAME, ONNX_TO_TRITON[inp.type], dims),)
    return meta, batched, inputs, tuple(outputs)


def _dims(dims: tuple[int, ...]) -> str:
    return "[ " + ", ".join(str(int(d)) for d in dims) + " ]"


def _tensor_block(kind: str, tensors: tuple[Tensor, ...]) -> list[str]:
    lines = [f"{kind} ["]
    for i, t in enumerate(tensors):
        sep = "," if i < len(tensors) - 1 else ""
        lines += ["  {", f'    name: "{t.name}"', f"    data_type: {t.data_type}", f"    dims: {_dims(t.dims)}",
                  "  }" + sep]
    return lines + ["]"]


def config_text(name: str, meta: dict[str, str], batched: bool, inputs: tuple[Tensor, ...],
                outputs: tuple[Tensor, ...], options: TritonOptions) -> str:
    """The ``config.pbtxt`` (protobuf text format of Triton's ModelConfig)."""
    max_batch = options.max_batch_size if batched else 0
    lines = [
        f"# {name} grasp network, model_version {meta.get('model_version', '?')!s}, written by export/triton.py.",
        f"# Input: float32 RGB 0..255, {inputs[0].dims} per image (normalisation is in the graph); object_scale "
        f"{meta.get('object_scale', '?')} network px per camera px.",
        "# Outputs: rects (cx, cy, w, h, theta) in network pixels and scores in [0, 1]; rank them with",
        "# grasp.postprocess.rank_grasps and map back with grasp.framing.Framing.to_frame.",
        f'name: "{name}"',
        f'platform: "{PLATFORM}"',
        f"max_batch_size: {max_batch}",
        *_tensor_block("input", inputs),
        *_tensor_block("output", outputs),
        "instance_group [",
        "  {",
        f"    count: {options.instance_count}",
        f"    kind: {options.instance_kind}",
        "  }",
        "]",
    ]
    if batched:
        preferred = sorted({b for b in options.preferred_batch_sizes if 1 <= b <= max_batch})
        lines += ["dynamic_batching {"]
        if preferred:
            lines += [f"  preferred_batch_size: {_dims(tuple(preferred))}"]
        lines += [f"  max_queue_delay_microseconds: {options.max_queue_delay_us}", "}"]
    return "\n".join(lines) + "\n"


def write_triton_repository(onnx_path: str | Path, repo_dir: str | Path,
                            options: TritonOptions = TritonOptions()) -> TritonModel:
    """Add ``onnx_path`` to the Triton model repository ``repo_dir`` (created; the model's files replaced)."""
    onnx_path, repo_dir = Path(onnx_path), Path(repo_dir)
    if options.max_batch_size < 1:
        raise ValueError(f"max_batch_size must be at least 1, got {options.max_batch_size}")
    meta, batched, inputs, outputs = inspect_model(onnx_path)
    name = meta.get("model_name") or onnx_path.stem
    version = _version(meta)
    model_dir = repo_dir / name
    (model_dir / str(version)).mkdir(parents=True, exist_ok=True)
    shutil.copyfile(onnx_path, model_dir / str(version) / MODEL_FILE)
    (model_dir / CONFIG_FILE).write_text(config_text(name, meta, batched, inputs, outputs, options))
    return TritonModel(model_dir, name, version, options.max_batch_size if batched else 0, inputs, outputs)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m export.triton", description=__doc__.splitlines()[0])
    p.add_argument("onnx", nargs="+", type=Path, help="ONNX model file(s) in the serving contract")
    p.add_argument("repository", type=Path, help="Triton model repository folder")
    p.add_argument("--max-batch", type=int, default=TritonOptions.max_batch_size)
    p.add_argument("--max-queue-delay-us", type=int, default=TritonOptions.max_queue_delay_us)
    p.add_argument("--kind", choices=["KIND_GPU", "KIND_CPU"], default=TritonOptions.instance_kind)
    args = p.parse_args(argv)
    options = TritonOptions(max_batch_size=args.max_batch, max_queue_delay_us=args.max_queue_delay_us,
                            instance_kind=args.kind)
    for path in args.onnx:
        print(json.dumps(write_triton_repository(path, args.repository, options).to_dict()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
