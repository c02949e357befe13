"""How well a K-hypothesis single-grasp checkpoint chooses among its hypotheses on a validation split.

Prints, as JSON: the served (most confident) hypothesis's top-1, the oracle (any of the K meets the rectangle
metric), how often each hypothesis is served, and the mean confidence of served hits and misses.

Usage: python scripts/singlegrasp_hypotheses.py CHECKPOINT [--seed S] [--split object|image] [--threads N]
"""

from __future__ import annotations

import argparse
import json

import numpy as np
import torch

from grasp.data import open_dataset, split_indices
from grasp.evaluation.metrics import correct
from grasp.evaluation.predict import EVAL_BATCH
from grasp.models import load_checkpoint


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("checkpoint")
    p.add_argument("--data", default="../shared/data/cornell-crops")
    p.add_argument("--split", choices=["object", "image"], default="object")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=1)
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    model, _ = load_checkpoint(args.checkpoint)
    ds = open_dataset(args.data, "cornell")
    _, val = split_indices(ds.group_ids, args.split, seed=args.seed)
    samples = [ds[int(i)] for i in val]
    hits, served, conf = [], [], []
    for i in range(0, len(samples), EVAL_BATCH):
        chunk = samples[i : i + EVAL_BATCH]
        x = torch.from_numpy(np.stack([s.image for s in chunk])).permute(0, 3, 1, 2).float()
        with torch.no_grad():
            rects, logits = model(x)
        for s, r, lg in zip(chunk, rects.numpy(), logits.numpy(), strict=True):
            hits.append(correct(r, s.positives))
            served.append(int(lg.argmax()))
            conf.append(float(1 / (1 + np.exp(-lg.max()))))
    hits, served, conf = np.array(hits), np.array(served), np.array(conf)
    served_hit = hits[np.arange(len(hits)), served]
    print(json.dumps({
        "checkpoint": args.checkpoint, "split": args.split, "seed": args.seed, "images": len(hits),
        "served_top1": float(served_hit.mean()), "oracle_any_of_k": float(hits.any(1).mean()),
        "per_hypothesis_hit_rate": hits.mean(0).round(3).tolist(),
        "served_share": (np.bincount(served, minlength=hits.shape[1]) / len(served)).round(3).tolist(),
        "confidence_served_hits": float(conf[served_hit].mean()) if served_hit.any() else None,
        "confidence_served_misses": float(conf[~served_hit].mean()) if (~served_hit).any() else None,
    }))


if __name__ == "__main__":
    main()
