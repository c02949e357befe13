"""Tracing a network into an ONNX graph: the one call of torch's exporter (the export's and a teacher's)."""

from __future__ import annotations

import warnings
from pathlib import Path

import torch
from torch import nn

from grasp.onnx_contract import INPUT_NAME, OPSET


def trace_to_onnx(module: nn.Module, input_size: int, path: str | Path, output_names: tuple[str, ...]) -> None:
    """Write ``module`` (images (N, 3, S, S) -> ``output_names``) to ``path``, the batch axis dynamic.

    The legacy (TorchScript) exporter: it warns about itself and about instance norm, which uses the input's
    statistics in eval mode too (the behaviour wanted); both warnings are silenced.
    """
    with warnings.catch_warnings(), torch.no_grad():
        warnings.simplefilter("ignore")
        torch.onnx.export(module, (torch.zeros(1, 3, input_size, input_size),), str(path),
                          input_names=[INPUT_NAME], output_names=list(output_names), opset_version=OPSET,
                          dynamo=False, dynamic_axes={n: {0: "batch"} for n in (INPUT_NAME, *output_names)})
