"""``grasp evaluate``: rectangle-metric accuracy of a checkpoint or ONNX model on a dataset split."""

from __future__ import annotations

import argparse
import json


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("evaluate", help="evaluate a model on a dataset split", description=__doc__)
    p.add_argument("--model", required=True, help="checkpoint (.pt) or ONNX file")
    p.add_argument("--data", default="../shared/data/cornell-crops")
    p.add_argument("--format", dest="data_format", choices=["cornell", "jacquard"], default="cornell")
    p.add_argument("--split", choices=["object", "image"], default="object")
    p.add_argument("--subset", choices=["val", "train", "all"], default="val")
    p.add_argument("--val-fraction", type=float, default=0.2)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--overlap", choices=["iou", "scorerect"], default="iou")
    p.add_argument("--threads", type=int, default=0)
    p.add_argument("--predictions", default=None, help="write per-image predictions to this JSON file")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import time

    import numpy as np
    from tqdm import tqdm

    from grasp.data import open_dataset, split_indices
    from grasp.evaluation.loading import open_predictor
    from grasp.evaluation.metrics import correct, size_ratio, topk_accuracy
    from grasp.evaluation.predict import predict_ranked
    from grasp.postprocess import grasps_to_json

    ds = open_dataset(args.data, args.data_format)
    train, val = split_indices(ds.group_ids, args.split, args.val_fraction, args.seed)
    idx = {"val": val, "train": train, "all": np.arange(len(ds))}[args.subset]
    predictor = open_predictor(args.model, args.threads)
    samples = [ds[int(i)] for i in tqdm(idx, desc="loading", leave=False)]
    images = [s.image for s in samples]
    t0 = time.perf_counter()
    ranked = predict_ranked(predictor, images)
    dt = time.perf_counter() - t0
    gts = [s.positives for s in samples]
    acc = topk_accuracy([r for r, _ in ranked], gts, (1, 5), args.overlap)
    acc.update({k: round(v, 3) for k, v in size_ratio([r for r, _ in ranked], gts).items()})
    result = {"model": args.model, "data": args.data, "split": args.split, "subset": args.subset,
              "images": len(images), "overlap": args.overlap, **acc, "images_per_s": round(len(images) / dt, 1)}
    print(f"{'model':<40} {'images':>7} {'top-1':>7} {'top-5':>7} {'img/s':>7}")
    print(f"{str(args.model):<40} {len(images):>7} {acc['top1']:>7.3f} {acc['top5']:>7.3f} {len(images) / dt:>7.1f}")
    if args.predictions:
        per_image = [{"sample_id": s.sample_id, "top1_correct": bool(correct(r[:1], s.positives, args.overlap).any()),
                      "grasps": grasps_to_json(r, sc)} for s, (r, sc) in zip(samples, ranked, strict=True)]
        with open(args.predictions, "w") as f:
            json.dump({"summary": result, "predictions": per_image}, f)
    print(json.dumps(result))
    return 0
