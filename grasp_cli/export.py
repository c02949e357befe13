"""``grasp export``: a grasp net's or the tool detector's checkpoint -> ONNX (+ contract and parity checks on real
images; + a Triton model repository)."""

from __future__ import annotations

import argparse
import json
import sys


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("export", help="export a checkpoint to ONNX", description=__doc__)
    p.add_argument("checkpoint")
    p.add_argument("--out", required=True, help="output .onnx file")
    p.add_argument("--version", default="1", help="model_version written into the metadata")
    p.add_argument("--data", default=None,
                   help="dataset root whose images drive the parity check: Cornell format for a grasp net, a "
                        "tool-scene split (e.g. RUN/data/heldout) for the detector; random images without it")
    p.add_argument("--atol", type=float, default=None,
                   help="largest torch-vs-onnxruntime difference accepted (default: export.PARITY_ATOL)")
    p.add_argument("--symmetries", default="",
                   help="multi-grasp and the detector: average the net over the input and these symmetries of it, "
                        "comma-separated from h (mirrored left-right), v (top-bottom), t (transposed) and their "
                        "products, or 'all'")
    p.add_argument("--triton", default=None, metavar="DIR",
                   help="also write an NVIDIA Triton model repository: DIR/<model_name>/config.pbtxt "
                        "(dynamic batching) and DIR/<model_name>/<version>/model.onnx")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from export import export_onnx
    from export.onnx_export import PARITY_ATOL, ExportError
    from grasp.models.symmetry import parse_symmetries

    try:
        atol = PARITY_ATOL if args.atol is None else args.atol
        report = export_onnx(args.checkpoint, args.out, args.version, atol=atol,
                             symmetries=parse_symmetries(args.symmetries), check_data=args.data)
    except (ExportError, ValueError) as e:
        print(f"grasp export: {e}", file=sys.stderr)
        return 1
    out = report.to_dict()
    if args.triton:
        from export.triton import write_triton_repository

        out["triton"] = write_triton_repository(args.out, args.triton).to_dict()
    print(json.dumps(out, indent=2))
    return 0
