"""Export a grasp checkpoint to ONNX in the serving contract (:mod:`grasp.onnx_contract` states it)."""

from __future__ import annotations

import json
import warnings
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
from grasp.onnx_contract import INPUT_NAME, METADATA_KEYS, OUTPUT_NAMES, SYMMETRIES_KEY, open_session

OPSET = 17
PARITY_ATOL = 1e-2  # pixels / score units; float32 kernels differ between torch and onnxruntime
AVERAGED_SUFFIX = "-avg"  # model_name of a symmetry-averaged export: "multigrasp-avg", served as "multi-avg"


class ExportError(RuntimeError):
    """The exported file breaks the contract or disagrees with torch; the message says how."""


class PredictContract(nn.Module):
    """Wraps a network so its ONNX graph outputs what its ``predict`` returns (the contract's outputs)."""

    def __init__(self, model: nn.Module) -> None:
        super().__init__()
        self.model = model

    def forward(self, image: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.model.predict(image)


@dataclass
class ExportReport:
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


def export_onnx(checkpoint: str | Path, out: str | Path, version: str = "1",
                check_images: np.ndarray | None = None, atol: float = PARITY_ATOL,
                symmetries: tuple[str, ...] = ("",)) -> ExportReport:
    """Export ``checkpoint`` to ``out`` (opset 17, dynamic batch), check it, and compare with torch.

    ``symmetries`` other than ``("",)`` (multi-grasp only): the graph averages the net over those symmetries of
    its input (:class:`grasp.models.multigrasp.SymmetryAveraged`; recorded as the ``symmetries`` metadata), and
    the model is named ``multigrasp-avg``, so that a service serves it beside the plain net.

    Raises :class:`ExportError` (and leaves no file at ``out``) when the written model breaks the
    contract or onnxruntime and torch disagree by more than ``atol`` on ``check_images``, as timm's
    exporter does.  Refuses (``grasp.manifest.ManifestError``, before any work) an ``out`` in a model store:
    export under ``runs/`` and ship from there (``grasp.manifest.ship``).

    Args:
        check_images (ndarray[N, S, S, 3] uint8 | None): images for the parity check; random
            images when None (pass real ones: random pixels exercise the net far from its data).
    """
    checkpoint, out = Path(checkpoint), Path(out)
    manifest.refuse_store_write(out)
    model, ckpt = load_checkpoint(checkpoint)
    if tuple(symmetries) != ("",):
        if not isinstance(model, MultiGraspNet):
            raise ValueError(f"symmetry averaging is for multi-grasp nets, not {ckpt['arch']!r}")
        model = SymmetryAveraged(model, tuple(symmetries))
    size = int(model.config.input_size)
    dummy = torch.zeros(1, 3, size, size)
    out.parent.mkdir(parents=True, exist_ok=True)
    with warnings.catch_warnings():
        # the legacy exporter warns about itself and about instance norm, which uses the
        # input's statistics in eval mode too (the behaviour we want)
        warnings.simplefilter("ignore")
        torch.onnx.export(PredictContract(model), (dummy,), str(out), input_names=[INPUT_NAME],
                          output_names=list(OUTPUT_NAMES), opset_version=OPSET, dynamo=False,
                          dynamic_axes={n: {0: "batch"} for n in (INPUT_NAME, *OUTPUT_NAMES)})
    proto = onnx.load(str(out))
    meta = _metadata(ckpt, model, version, checkpoint)
    onnx.helper.set_model_props(proto, meta)
    proto.doc_string = f"{ckpt['arch']} grasp network; see export/onnx_export.py for the I/O contract"
    onnx.checker.check_model(proto, full_check=True)
    onnx.save(proto, str(out))
    if check_images is None:
        check_images = np.random.default_rng(0).integers(0, 256, (4, size, size, 3), dtype=np.uint8)
    try:
        check_contract(out, size)
        diff = parity_check(model, out, check_images)
        bad = {k: v for k, v in diff.items() if not v <= atol}
        if bad:
            raise ExportError(f"onnxruntime and torch disagree on {len(check_images)} images: max |diff| "
                              + ", ".join(f"{k} {v:.3g}" for k, v in bad.items()) + f" > {atol:g}")
    except Exception:
        out.unlink(missing_ok=True)
        raise
    return ExportReport(out, meta, diff, len(check_images))


def check_contract(onnx_path: str | Path, size: int) -> None:
    """Check the written file as the service will read it: input, outputs and their shapes, metadata."""
    session = open_session(onnx_path)
    inputs = [(i.name, len(i.shape)) for i in session.get_inputs()]
    outputs = [(o.name, len(o.shape)) for o in session.get_outputs()]
    if inputs != [(INPUT_NAME, 4)] or outputs != list(zip(OUTPUT_NAMES, (3, 2), strict=True)):
        raise ExportError(f"{onnx_path}: inputs {inputs} / outputs {outputs} are not the contract's "
                          "image[N,3,S,S] -> rects[N,K,5], scores[N,K]")
    meta = session.get_modelmeta().custom_metadata_map
    missing = [k for k in METADATA_KEYS if k not in meta]
    if missing:
        raise ExportError(f"{onnx_path}: metadata lacks {missing}")
    rects, scores = session.run(list(OUTPUT_NAMES), {INPUT_NAME: np.zeros((2, 3, size, size), np.float32)})
    if rects.shape[0] != 2 or rects.shape[2] != 5 or scores.shape != rects.shape[:2]:
        raise ExportError(f"{onnx_path}: a batch of 2 gave rects {rects.shape} and scores {scores.shape}")
    if not (np.isfinite(rects).all() and np.all((scores >= 0) & (scores <= 1))):
        raise ExportError(f"{onnx_path}: non-finite rectangles or scores outside [0, 1] on a blank image")


def parity_check(model: nn.Module, onnx_path: str | Path, images: np.ndarray) -> dict[str, float]:
    """Max abs difference of ``rects`` and ``scores`` between torch and onnxruntime on ``images``."""
    session = open_session(onnx_path)
    x = np.ascontiguousarray(images.transpose(0, 3, 1, 2), dtype=np.float32)
    rects_o, scores_o = session.run(list(OUTPUT_NAMES), {INPUT_NAME: x})
    with torch.no_grad():
        rects_t, scores_t = model.eval().predict(torch.from_numpy(x))
    return {"rects": float(np.abs(rects_o - rects_t.numpy()).max()),
            "scores": float(np.abs(scores_o - scores_t.numpy()).max())}
