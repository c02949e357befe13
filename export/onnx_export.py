"""Export a checkpoint to ONNX in its serving contract, and check the written file: the one exporter.

A grasp net's contract is :mod:`grasp.onnx_contract`'s (:data:`GRASP`); the tool detector's is
``grasp.objdet_post``'s grasp layout (``export.objdet.DETECTOR``: its metadata, symmetry averaging and frames).
Every export runs ``onnx.checker``, the contract check (:func:`check_contract`, the file read as the service reads
it) and the parity check (:func:`parity_check`: onnxruntime against torch within :data:`PARITY_ATOL`).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import onnx
import torch
from torch import nn

from grasp import manifest
from grasp.framing import DEFAULT_SCALE
from grasp.models import load_checkpoint
from grasp.models.multigrasp import MultiGraspNet, SymmetryAveraged
from grasp.models.onnx_graph import trace_to_onnx
from grasp.onnx_contract import INPUT_NAME, METADATA_KEYS, OUTPUT_NAMES, SYMMETRIES_KEY, open_session

PARITY_ATOL = 1e-2  # pixels / score units; float32 kernels differ between torch and onnxruntime
AVERAGED_SUFFIX = "-avg"  # model_name of a symmetry-averaged export: "multigrasp-avg", served as "multi-avg"
PARITY_IMAGES = 16  # frames of a --data root that drive the parity check
PARITY_RANDOM_IMAGES = 4  # random images when no frames are given


class ExportError(RuntimeError):
    """The exported file breaks the contract or disagrees with torch; the message says how."""


class PredictContract(nn.Module):
    """Wraps a network so its ONNX graph outputs what its ``predict`` returns (the contract's outputs)."""

    def __init__(self, model: nn.Module) -> None:
        super().__init__()
        self.model = model

    def forward(self, image: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.model.predict(image)


@dataclass(frozen=True)
class Target:
    """What one kind of network exports and how its file is checked.

    ``outputs``: the two output names, the first [N, K, ``box_dim``], the second [N, K] (``score_rank`` 2) or
    [N, K, C] (3); ``metadata(ckpt, model, version, checkpoint)``: the ``metadata_props`` (``metadata_keys`` all
    among them); ``averaged(model, symmetries)``: the net averaged over symmetries of its input;
    ``frames(root, n)``: n real images (N, S, S, 3) uint8 of a dataset root of its data, for the parity check.
    """

    outputs: tuple[str, str]
    box_dim: int
    score_rank: int
    metadata_keys: tuple[str, ...]
    metadata: Callable[[dict, nn.Module, str, Path], dict[str, str]]
    averaged: Callable[[nn.Module, tuple[str, ...]], nn.Module]
    frames: Callable[[str | Path, int], np.ndarray]
    doc: str


@dataclass
class ExportReport:
    """Where the export went, its metadata and the parity check's largest differences per output."""

    path: Path
    metadata: dict[str, str]
    max_abs_diff: dict[str, float]
    images_checked: int

    def to_dict(self) -> dict:
        return {"path": str(self.path), "metadata": self.metadata, "max_abs_diff": self.max_abs_diff,
                "images_checked": self.images_checked}


def _metadata(ckpt: dict, model: nn.Module, version: str, checkpoint: Path) -> dict[str, str]:
    cfg = ckpt["config"]
    metrics = ckpt.get("metrics", {})
    return {
        "model_name": ckpt["arch"] + (AVERAGED_SUFFIX if isinstance(model, SymmetryAveraged) else ""),
        "model_version": version,
        "input_size": str(model.config.input_size),
        "object_scale": str(DEFAULT_SCALE),
        "mean": json.dumps(ckpt["normalization"]["mean"]),
        "std": json.dumps(ckpt["normalization"]["std"]),
        "anchors": json.dumps(cfg.get("anchors", [])),
        "config": json.dumps(cfg),
        "val_accuracy": json.dumps({k: v for k, v in metrics.items() if k.startswith("top")}),
        "train_config": json.dumps(ckpt.get("train_config", {})),
        "checkpoint": checkpoint.name,
        SYMMETRIES_KEY: json.dumps(list(getattr(model, "symmetries", ("",)))),
    }


def _grasp_averaged(model: nn.Module, symmetries: tuple[str, ...]) -> nn.Module:
    if not isinstance(model, MultiGraspNet):
        raise ValueError(f"symmetry averaging is for multi-grasp nets (and the detector), not {type(model).__name__}")
    return SymmetryAveraged(model, symmetries)


def _cornell_frames(root: str | Path, n: int) -> np.ndarray:
    from grasp.data import open_dataset

    ds = open_dataset(root)
    return np.stack([ds[int(i)].image for i in np.linspace(0, len(ds) - 1, n).astype(int)])


GRASP = Target(OUTPUT_NAMES, box_dim=5, score_rank=2, metadata_keys=METADATA_KEYS, metadata=_metadata,
               averaged=_grasp_averaged, frames=_cornell_frames,
               doc="{arch} grasp network; see export/onnx_export.py for the I/O contract")


def target_of(arch: str) -> Target:
    """The export target of a checkpoint's ``arch``: the detector's (``export.objdet``), else the grasp nets'."""
    if arch == "objdet":
        from export.objdet import DETECTOR

        return DETECTOR
    return GRASP


def export_onnx(checkpoint: str | Path, out: str | Path, version: str = "1",
                check_images: np.ndarray | None = None, atol: float = PARITY_ATOL,
                symmetries: tuple[str, ...] = ("",), check_data: str | Path | None = None) -> ExportReport:
    """Export ``checkpoint`` (a grasp net or the tool detector) to ``out`` (opset 17, dynamic batch), check it,
    and compare with torch.

    ``symmetries`` other than ``("",)`` (multi-grasp and the detector): the graph averages the net over those
    symmetries of its input (``SymmetryAveraged`` of :mod:`grasp.models.multigrasp` or
    :mod:`grasp.models.objdet`; recorded as the ``symmetries`` metadata); a multi-grasp one is named
    ``multigrasp-avg``, so that a service serves it beside the plain net.

    Raises :class:`ExportError` (and leaves no file at ``out``) when the written model breaks the
    contract or onnxruntime and torch disagree by more than ``atol`` on ``check_images``, as timm's
    exporter does.  Refuses (``grasp.manifest.ManifestError``, before any work) an ``out`` in a model store:
    export under ``runs/`` and ship from there (``grasp.manifest.ship``).

    Args:
        check_images (ndarray[N, S, S, 3] uint8 | None): images for the parity check; else
            :data:`PARITY_IMAGES` frames of ``check_data`` (a dataset root of the network's data: Cornell
            format, or a tool-scene split); random images when neither is given (pass real ones: random
            pixels exercise the net far from its data).
    """
    checkpoint, out = Path(checkpoint), Path(out)
    manifest.refuse_store_write(out)
    model, ckpt = load_checkpoint(checkpoint)
    target = target_of(ckpt["arch"])
    if tuple(symmetries) != ("",):
        model = target.averaged(model, tuple(symmetries))
    size = int(model.config.input_size)
    if check_images is None and check_data is not None:
        check_images = target.frames(check_data, PARITY_IMAGES)
    out.parent.mkdir(parents=True, exist_ok=True)
    trace_to_onnx(PredictContract(model), size, out, tuple(target.outputs))
    proto = onnx.load(str(out))
    meta = target.metadata(ckpt, model, version, checkpoint)
    onnx.helper.set_model_props(proto, meta)
    proto.doc_string = target.doc.format(arch=ckpt["arch"])
    onnx.checker.check_model(proto, full_check=True)
    onnx.save(proto, str(out))
    if check_images is None:
        shape = (PARITY_RANDOM_IMAGES, size, size, 3)
        check_images = np.random.default_rng(0).integers(0, 256, shape, dtype=np.uint8)
    try:
        check_contract(out, size, target)
        diff = parity_check(model, out, check_images, target.outputs)
        bad = {k: v for k, v in diff.items() if not v <= atol}
        if bad:
            raise ExportError(f"onnxruntime and torch disagree on {len(check_images)} images: max |diff| "
                              + ", ".join(f"{k} {v:.3g}" for k, v in bad.items()) + f" > {atol:g}")
    except Exception:
        out.unlink(missing_ok=True)
        raise
    return ExportReport(out, meta, diff, len(check_images))


def check_contract(onnx_path: str | Path, size: int, target: Target = GRASP) -> None:
    """Check the written file as the service will read it: input, outputs and their shapes, metadata."""
    session = open_session(onnx_path)
    names = target.outputs
    inputs = [(i.name, len(i.shape)) for i in session.get_inputs()]
    outputs = [(o.name, len(o.shape)) for o in session.get_outputs()]
    if inputs != [(INPUT_NAME, 4)] or outputs != list(zip(names, (3, target.score_rank), strict=True)):
        scores = "[N,K]" if target.score_rank == 2 else "[N,K,C]"
        raise ExportError(f"{onnx_path}: inputs {inputs} / outputs {outputs} are not the contract's "
                          f"image[N,3,S,S] -> {names[0]}[N,K,{target.box_dim}], {names[1]}{scores}")
    meta = session.get_modelmeta().custom_metadata_map
    missing = [k for k in target.metadata_keys if k not in meta]
    if missing:
        raise ExportError(f"{onnx_path}: metadata lacks {missing}")
    boxes, scores = session.run(list(names), {INPUT_NAME: np.zeros((2, 3, size, size), np.float32)})
    if boxes.shape[0] != 2 or boxes.shape[2] != target.box_dim or scores.shape[:2] != boxes.shape[:2]:
        raise ExportError(f"{onnx_path}: a batch of 2 gave {names[0]} {boxes.shape} and {names[1]} {scores.shape}")
    if not (np.isfinite(boxes).all() and np.all((scores >= 0) & (scores <= 1))):
        raise ExportError(f"{onnx_path}: non-finite {names[0]} or {names[1]} outside [0, 1] on a blank image")


def parity_check(model: nn.Module, onnx_path: str | Path, images: np.ndarray,
                 outputs: tuple[str, str] = OUTPUT_NAMES) -> dict[str, float]:
    """Max abs difference of each of the two ``outputs`` between torch (``predict``) and onnxruntime on
    ``images`` (N, S, S, 3)."""
    session = open_session(onnx_path)
    x = np.ascontiguousarray(images.transpose(0, 3, 1, 2), dtype=np.float32)
    got = session.run(list(outputs), {INPUT_NAME: x})
    with torch.no_grad():
        want = model.eval().predict(torch.from_numpy(x))
    return {name: float(np.abs(o - t.numpy()).max()) for name, o, t in zip(outputs, got, want, strict=True)}
