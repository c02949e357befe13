"""The tool detector's part of the one exporter (``export.onnx_export``, ``grasp export``), and the stamp.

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

``grasp export runs/objdet/best.pt --out runs/objdet/objdet.onnx`` exports (parity frames: ``--data`` a
tool-scene split); ``python -m export.objdet --stamp runs/objdet/objdet.onnx runs/objdet/stamped.onnx --version 2
--conf-threshold 0.4`` rewrites the metadata of an exported file (same graph and weights) with a new version and
threshold; ``--conf-thresholds '{"hammer": 0.57, ...}'`` adds per-class thresholds (``conf_thresholds``),
``--nms agnostic`` class-agnostic NMS (``nms``; both chosen together on validation scenes).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import onnx
from torch import nn

from export.onnx_export import Target
from grasp import manifest
from grasp.framing import DEFAULT_SCALE
from grasp.models.objdet import SymmetryAveraged
from grasp.objdet_post import (
    CLASS_CONF_KEY,
    CONF_KEY,
    DEFAULT_CONF,
    NMS_CLASS,
    NMS_KEY,
    NMS_MODES,
    OBJDET_MODEL_NAME,
    OBJDET_OUTPUT_NAMES,
    OBJECT_SCALE_KEY,
    parse_class_conf,
)
from grasp.onnx_contract import SYMMETRIES_KEY

TRAINING_OBJECT_SCALE = DEFAULT_SCALE  # sim tool scenes: 1.66 mm per pixel = Cornell's 1.16 mm at 0.7
METADATA_KEYS = ("model_name", "model_version", "input_size", "classes", "mean", "std", "config", "map50",
                 "checkpoint", OBJECT_SCALE_KEY, CONF_KEY, SYMMETRIES_KEY)
HELD_OUT_METRICS = ("map50", "ap50")  # of the checkpoint's metrics, what the map50 metadata records


def metadata(ckpt: dict, model: nn.Module, version: str, checkpoint: Path) -> dict[str, str]:
    """The detector's ``metadata_props`` (its threshold :data:`~grasp.objdet_post.DEFAULT_CONF` until stamped)."""
    cfg = model.config
    metrics = ckpt.get("metrics", {})
    return {
        "model_name": OBJDET_MODEL_NAME,
        "model_version": version,
        "input_size": str(cfg.input_size),
        "classes": json.dumps(list(cfg.classes)),
        "mean": json.dumps(list(cfg.mean)),
        "std": json.dumps(list(cfg.std)),
        "config": json.dumps(cfg.to_dict()),
        "map50": json.dumps({k: metrics[k] for k in HELD_OUT_METRICS if k in metrics}),
        "checkpoint": checkpoint.name,
        OBJECT_SCALE_KEY: str(TRAINING_OBJECT_SCALE),
        CONF_KEY: str(DEFAULT_CONF),
        SYMMETRIES_KEY: json.dumps(list(getattr(model, "symmetries", ("",)))),
    }


def scene_frames(root: str | Path, n: int) -> np.ndarray:
    """``n`` frames (N, S, S, 3) uint8 spread over a tool-scene split (``sim.tool_scenes`` layout)."""
    from grasp.data.tool_scenes import ToolDataset

    ds = ToolDataset(root)
    return np.stack([ds[int(i)].image for i in np.linspace(0, len(ds) - 1, min(n, len(ds))).astype(int)])


DETECTOR = Target(OBJDET_OUTPUT_NAMES, box_dim=4, score_rank=3, metadata_keys=METADATA_KEYS, metadata=metadata,
                  averaged=SymmetryAveraged, frames=scene_frames,
                  doc="tool detector; see export/objdet.py for the I/O contract")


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


def main(argv: list[str] | None = None) -> None:
    """``--stamp SRC OUT``: rewrite an exported detector's metadata; exporting is ``grasp export``'s."""
    ap = argparse.ArgumentParser(description="Stamp an exported tool detector's version and thresholds.")
    ap.add_argument("checkpoint", type=Path, help="with --stamp, an exported ONNX file")
    ap.add_argument("out", type=Path)
    ap.add_argument("--version", default="1")
    ap.add_argument("--conf-threshold", type=float, default=DEFAULT_CONF,
                    help="the detector's confidence threshold (chosen on validation scenes)")
    ap.add_argument("--conf-thresholds", type=json.loads, default=None,
                    help='with --stamp: per-class thresholds, JSON {"class": threshold} (conf_thresholds metadata)')
    ap.add_argument("--nms", choices=NMS_MODES, default=NMS_CLASS,
                    help="with --stamp: class-aware NMS, or agnostic (one box per object, chosen with the thresholds)")
    ap.add_argument("--stamp", action="store_true", help="rewrite an exported file's metadata only")
    args = ap.parse_args(argv)
    if not args.stamp:
        raise SystemExit(f"export.objdet: exporting a checkpoint is `grasp export {args.checkpoint} --out {args.out} "
                         f"--version {args.version}` (its parity and contract checks included); this module stamps "
                         "an exported file (--stamp)")
    try:
        print(json.dumps(stamp(args.checkpoint, args.out, args.version, args.conf_threshold,
                               class_thresholds=args.conf_thresholds, nms_mode=args.nms), indent=1))
    except ValueError as e:
        raise SystemExit(f"export.objdet: {e}") from None


if __name__ == "__main__":
    main()
