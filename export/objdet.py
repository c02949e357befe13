"""Export a tool-detector checkpoint (``grasp.training.objdet``) to ONNX in the detector contract.

Contract (read by ``grasp.objdet_post``, the service and the sim benchmark):

* input ``image``: float32 [N, 3, S, S], RGB 0..255 (normalisation is in the graph);
* outputs ``boxes`` float32 [N, K, 4] (x0, y0, x1, y1 in input pixels) and
  ``scores`` float32 [N, K, C] in [0, 1] (objectness x class probability);
* ``metadata_props``: model_name ``objdet``, model_version, input_size,
  classes (JSON list, output order), mean, std, config, map50 (held-out), checkpoint,
  object_scale (detector px per Cornell camera px: the tool scenes render at the sim camera's
  nominal 1.66 mm per pixel, i.e. grasp.framing.DEFAULT_SCALE, so the service frames the detector's
  input at the same metres per pixel as the grasp net's) and conf_threshold (the confidence a
  detection needs, chosen on validation scenes: ``loadtest/tools_cell_detect.py --choose``) and
  symmetries (the input symmetries the graph averages over, ``--symmetries``; ``[""]``: none).

``python -m export.objdet runs/objdet/best.pt runs/objdet/objdet.onnx --conf-threshold 0.4``;
``python -m export.objdet --stamp runs/objdet/objdet.onnx runs/objdet/stamped.onnx --version 2 --conf-threshold 0.4``
rewrites the metadata of an exported file (same graph and weights) with a new version and threshold;
``--conf-thresholds '{"hammer": 0.57, ...}'`` adds per-class thresholds (``conf_thresholds``), ``--nms agnostic``
class-agnostic NMS (``nms``; both chosen together on validation scenes).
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
from grasp import manifest
from grasp.framing import DEFAULT_SCALE
from grasp.models.objdet import ObjDet, SymmetryAveraged, load_objdet
from grasp.models.symmetry import SYMMETRIES, parse_symmetries
from grasp.objdet_post import (
    CLASS_CONF_KEY,
    CONF_KEY,
    DEFAULT_CONF,
    NMS_CLASS,
    NMS_KEY,
    NMS_MODES,
    OBJDET_MODEL_NAME,
    OBJECT_SCALE_KEY,
    parse_class_conf,
)
from grasp.onnx_contract import SYMMETRIES_KEY, open_session

OPSET = 17
PARITY_ATOL = 1e-3  # pixels / score units


TRAINING_OBJECT_SCALE = DEFAULT_SCALE  # sim tool scenes: 1.66 mm per pixel = Cornell's 1.16 mm at 0.7


def export_objdet(
    checkpoint: str | Path,
    out: str | Path,
    version: str = "1",
    check_images: np.ndarray | None = None,
    conf_threshold: float = DEFAULT_CONF,
    symmetries: tuple[str, ...] = ("",),
) -> ExportReport:
    """Export, run the ONNX checker, and compare onnxruntime with torch on ``check_images`` (N, S, S, 3) uint8.

    ``symmetries`` other than ``("",)``: the graph averages the detector over those symmetries of its input
    (:class:`grasp.models.objdet.SymmetryAveraged`; recorded as the ``symmetries`` metadata).  Refuses an
    ``out`` in a model store (``grasp.manifest.refuse_store_write``).
    """
    checkpoint, out = Path(checkpoint), Path(out)
    manifest.refuse_store_write(out)
    net, ckpt = load_objdet(checkpoint)
    model = net if tuple(symmetries) == ("",) else SymmetryAveraged(net, tuple(symmetries))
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
        OBJECT_SCALE_KEY: str(TRAINING_OBJECT_SCALE),
        CONF_KEY: str(conf_threshold),
        SYMMETRIES_KEY: json.dumps(list(getattr(model, "symmetries", ("",)))),
    }
    onnx.helper.set_model_props(proto, meta)
    proto.doc_string = "tool detector; see export/objdet.py for the I/O contract"
    onnx.checker.check_model(proto, full_check=True)
    onnx.save(proto, str(out))
    if check_images is None:
        check_images = np.random.default_rng(0).integers(0, 256, (2, size, size, 3), dtype=np.uint8)
    return ExportReport(out, meta, parity_check(model, out, check_images), len(check_images))


def stamp(src: str | Path, out: str | Path, version: str, conf_threshold: float,
          object_scale: float = TRAINING_OBJECT_SCALE, class_thresholds: dict[str, float] | None = None,
          nms_mode: str = NMS_CLASS) -> dict[str, str]:
    """Rewrite an exported detector's metadata (``model_version``, ``conf_threshold``, ``object_scale``, ``nms``
    and, given ``class_thresholds``, ``conf_thresholds``, else none; the graph and weights unchanged) into
    ``out`` (never in a model store: ``grasp.manifest.refuse_store_write``); returns the new metadata."""
    manifest.refuse_store_write(Path(out))
    if not 0.0 <= conf_threshold <= 1.0:
        raise ValueError(f"conf_threshold must be in [0, 1], got {conf_threshold}")
    if nms_mode not in NMS_MODES:
        raise ValueError(f"nms must be one of {NMS_MODES}, got {nms_mode!r}")
    proto = onnx.load(str(src))
    meta = {p.key: p.value for p in proto.metadata_props}
    if meta.get("model_name") != OBJDET_MODEL_NAME:
        raise ValueError(f"{src} is not an objdet export (model_name {meta.get('model_name')!r})")
    meta.update({"model_version": version, OBJECT_SCALE_KEY: str(object_scale), CONF_KEY: str(conf_threshold),
                 NMS_KEY: nms_mode})
    meta.pop(CLASS_CONF_KEY, None)
    if class_thresholds:
        checked = parse_class_conf(class_thresholds, tuple(json.loads(meta["classes"])))
        meta[CLASS_CONF_KEY] = json.dumps(checked)
    del proto.metadata_props[:]
    onnx.helper.set_model_props(proto, meta)
    onnx.checker.check_model(proto, full_check=True)
    onnx.save(proto, str(out))
    return meta


def parity_check(model: ObjDet | SymmetryAveraged, onnx_path: str | Path, images: np.ndarray) -> dict[str, float]:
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
    ap.add_argument("checkpoint", type=Path, help="checkpoint (or, with --stamp, an exported ONNX file)")
    ap.add_argument("out", type=Path)
    ap.add_argument("--version", default="1")
    ap.add_argument("--conf-threshold", type=float, default=DEFAULT_CONF,
                    help="the detector's confidence threshold (chosen on validation scenes)")
    ap.add_argument("--conf-thresholds", type=json.loads, default=None,
                    help='with --stamp: per-class thresholds, JSON {"class": threshold} (conf_thresholds metadata)')
    ap.add_argument("--nms", choices=NMS_MODES, default=NMS_CLASS,
                    help="with --stamp: class-aware NMS, or agnostic (one box per object, chosen with the thresholds)")
    ap.add_argument("--symmetries", default="",
                    help=f"average the detector over the input and these symmetries of it, comma-separated from "
                         f"{SYMMETRIES[1:]} (h: mirrored left-right, v: top-bottom, t: transposed), or 'all'")
    ap.add_argument("--stamp", action="store_true", help="rewrite an exported file's metadata only")
    args = ap.parse_args(argv)
    try:
        if args.stamp:
            print(json.dumps(stamp(args.checkpoint, args.out, args.version, args.conf_threshold,
                                   class_thresholds=args.conf_thresholds, nms_mode=args.nms), indent=1))
            return
        report = export_objdet(args.checkpoint, args.out, args.version, conf_threshold=args.conf_threshold,
                               symmetries=parse_symmetries(args.symmetries))
    except ValueError as e:
        raise SystemExit(f"export.objdet: {e}") from None
    print(json.dumps(report.to_dict(), indent=1))


if __name__ == "__main__":
    main()
