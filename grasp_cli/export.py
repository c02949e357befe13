"""``grasp export``: checkpoint -> ONNX (+ parity check on real images; + a Triton model repository)."""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

PARITY_IMAGES = 16


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("export", help="export a checkpoint to ONNX", description=__doc__)
    p.add_argument("checkpoint")
    p.add_argument("--out", required=True, help="output .onnx file")
    p.add_argument("--version", default="1", help="model_version written into the metadata")
    p.add_argument("--data", default=None, help="Cornell-format root whose images drive the parity check")
    p.add_argument("--atol", type=float, default=None,
                   help="largest torch-vs-onnxruntime difference accepted (default: export.PARITY_ATOL)")
    p.add_argument("--symmetries", default="",
                   help="multi-grasp: average the net over the input and these symmetries of it, comma-separated "
                        "from h (mirrored left-right), v (top-bottom), t (transposed) and their products, or 'all'")
    p.add_argument("--triton", default=None, metavar="DIR",
                   help="also write an NVIDIA Triton model repository: DIR/<model_name>/config.pbtxt "
                        "(dynamic batching) and DIR/<model_name>/<version>/model.onnx")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from export import export_onnx
    from export.onnx_export import PARITY_ATOL, ExportError
    from grasp.models.symmetry import parse_symmetries

    images = None
    if args.data:
        from grasp.data import open_dataset

        ds = open_dataset(args.data)
        idx = np.linspace(0, len(ds) - 1, PARITY_IMAGES).astype(int)
        images = np.stack([ds[int(i)].image for i in idx])
    try:
        report = export_onnx(args.checkpoint, args.out, args.version, images,
                             PARITY_ATOL if args.atol is None else args.atol,
                             symmetries=parse_symmetries(args.symmetries))
    except (ExportError, ValueError) as e:
        print(f"grasp export: {e}", file=sys.stderr)
        return 1
    out = report.to_dict()
    if args.triton:
        from export.triton import write_triton_repository

        out["triton"] = write_triton_repository(args.out, args.triton).to_dict()
    print(json.dumps(out, indent=2))
    return 0
