"""Export a tool-detector checkpoint (``grasp.training.objdet``) to ONNX in the detector contract.

Contract (read by ``grasp.objdet_post``, the service and the sim benchmark):

* input ``image``: float32 [N, 3, S, S], RGB 0..255 (normalisation is in the graph);
* outputs ``boxes`` float32 [N, K, 4] (x0, y0, x1, y1 in input pixels) and
  ``scores`` float32 [N, K, C] in [0, 1] (objectness x class probability);
* ``metadata_props``: model_name ``objdet``, model_version, input_size,
  classes (JSON list, output order), mean, std, config, map50 (held-out), checkpoint.

``python -m export.objdet runs/objdet/best.pt models/objdet.onnx``
"""

from __future__ import annotations

import argparse
import json
import warnings
from pathlib import Path

import numpy as np
import onnx
import torch

from export.onnx_export import ExportReport, PredictContract
from grasp.models.objdet import ObjDet, load_objdet
from grasp.objdet_post import OBJDET_MODEL_NAME
from grasp.onnx_contract import open_session

OPSET = 17
PARITY_ATOL = 1e-3  # pixels / score units


def export_objdet(
    checkpoint: str | Path, out: str | Path, version: str = "1", check_images: np.ndarray | None = None
) -> ExportReport:
    """Export, run the ONNX checker, and compare onnxruntime with torch on ``check_images`` (N, S, S, 3) uint8."""
    checkpoint, out = Path(checkpoint), Path(out)
    model, ckpt = load_objdet(checkpoint)
    size = int(model.config.input_size)
    out.parent.mkdir(parents=True, exist_ok=True)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the legacy exporter warns about itself
        torch.onnx.export(
            PredictContract(model),
            (torch.zeros(1, 3, size, size),),
            str(out),
            input_names=["image"],
            output_names=["boxes", "scores"],
            opset_version=OPSET,
            dynamo=False,
            dynamic_axes={"image": {0: "batch"}, "boxes": {0: "batch"}, "scores": {0: "batch"}},
        )
    proto = onnx.load(str(out))
    cfg = model.config
    meta = {
        "model_name": OBJDET_MODEL_NAME,
        "model_version": version,
        "input_size": str(size),
        "classes": json.dumps(list(cfg.classes)),
        "mean": json.dumps(list(cfg.mean)),
        "std": json.dumps(list(cfg.std)),
        "config": json.dumps(cfg.to_dict()),
        "map50": json.dumps(ckpt.get("metrics", {})),
        "checkpoint": checkpoint.name,
    }
    onnx.helper.set_model_props(proto, meta)
    proto.doc_string = "tool detector; see export/objdet.py for the I/O contract"
    onnx.checker.check_model(proto, full_check=True)
    onnx.save(proto, str(out))
    if check_images is None:
        check_images = np.random.default_rng(0).integers(0, 256, (2, size, size, 3), dtype=np.uint8)
    return ExportReport(out, meta, parity_check(model, out, check_images), len(check_images))


def parity_check(model: ObjDet, onnx_path: str | Path, images: np.ndarray) -> dict[str, float]:
    """Max abs difference of ``boxes`` and ``scores`` between torch and onnxruntime on images (N, S, S, 3)."""
    session = open_session(onnx_path)
    x = np.ascontiguousarray(images.transpose(0, 3, 1, 2), dtype=np.float32)
    boxes_o, scores_o = session.run(["boxes", "scores"], {"image": x})
    with torch.no_grad():
        boxes_t, scores_t = model.eval().predict(torch.from_numpy(x))
    return {
        "boxes": float(np.abs(boxes_o - boxes_t.numpy()).max()),
        "scores": float(np.abs(scores_o - scores_t.numpy()).max()),
    }


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description="Export a tool-detector checkpoint to ONNX.")
    ap.add_argument("checkpoint", type=Path)
    ap.add_argument("out", type=Path)
    ap.add_argument("--version", default="1")
    args = ap.parse_args(argv)
    report = export_objdet(args.checkpoint, args.out, args.version)
    print(json.dumps(report.to_dict(), indent=1))


if __name__ == "__main__":
    main()
