"""``grasp train``: train a grasp network or the tool detector (``--model objdet``), through the one loop.

Flags left out take the model's defaults (``grasp.training.train.TrainConfig.defaults``: the detector's schedule
differs from the grasp nets')."""

from __future__ import annotations

import argparse
import json
import logging
from dataclasses import fields, replace

from grasp.models import ARCHS
from grasp.training.train import TrainConfig


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("train", help="train a grasp network or the tool detector", description=__doc__)
    d, od = TrainConfig(), TrainConfig.defaults("objdet")
    p.add_argument("--model", dest="arch", choices=list(ARCHS), default=d.arch)
    p.add_argument("--data", nargs="+", default=None,
                   help=f"dataset root(s) (default {d.data}; objdet: tool-scene roots with train/ and heldout/, "
                        f"default {od.data})")
    p.add_argument("--data-repeat", nargs="+", type=int, default=d.data_repeat,
                   help="training copies of each root per epoch, one count per --data root (oversample a small one)")
    p.add_argument("--format", dest="data_format", choices=["cornell", "jacquard"], default=d.data_format)
    p.add_argument("--split", choices=["object", "image"], default=d.split)
    p.add_argument("--val-fraction", type=float, default=d.val_fraction)
    p.add_argument("--epochs", type=int, default=None, help=f"default {d.epochs}; objdet {od.epochs}")
    p.add_argument("--batch-size", type=int, default=None, help=f"default {d.batch_size}; objdet {od.batch_size}")
    p.add_argument("--lr", type=float, default=None, help=f"default {d.lr}; objdet {od.lr}")
    p.add_argument("--warmup-epochs", type=float, default=d.warmup_epochs, help="linear LR warm-up, then cosine")
    p.add_argument("--warmup-steps", type=int, default=None,
                   help=f"warm-up in steps instead (default {d.warmup_steps}: --warmup-epochs; "
                        f"objdet {od.warmup_steps})")
    p.add_argument("--weight-decay", type=float, default=None,
                   help=f"default {d.weight_decay}; objdet {od.weight_decay}")
    p.add_argument("--time-limit-s", type=float, default=d.time_limit_s,
                   help="wall-clock budget: the cosine follows the elapsed time when it is ahead and the run stops "
                        "at it (0: none)")
    p.add_argument("--seed", type=int, default=d.seed)
    p.add_argument("--out", default=None,
                   help=f"run directory: checkpoints, log.jsonl, curves.png (default {d.out}; objdet {od.out})")
    p.add_argument("--num-anchors", type=int, default=d.num_anchors)
    p.add_argument("--anchor-design", choices=["kmeans", "angles"], default=d.anchor_design,
                   help="multigrasp anchors: k-means on size and angle, or the median size at even angles")
    p.add_argument("--ignore-radius", type=int, default=d.ignore_radius,
                   help="multigrasp: the same anchor in patches this close to a positive gets no class loss")
    p.add_argument("--multi-loss", type=json.loads, default=d.multi_loss, dest="multi_loss",
                   help='multigrasp loss overrides as JSON, e.g. \'{"w_iou": 0, "score_target": "iou"}\'')
    p.add_argument("--teacher", type=json.loads, default=d.teacher,
                   help='multigrasp: distil a symmetry-averaged net, as JSON: \'{"checkpoint": "models/checkpoints/'
                        'multigrasp-v8.pt", "symmetries": "all", "w_score": 1, "w_offsets": 1}\' '
                        '(grasp.training.distill.TeacherConfig)')
    p.add_argument("--loss", choices=["iou", "mse"], default=d.loss, help="single-grasp regression loss")
    p.add_argument("--hypotheses", type=int, default=None,
                   help="single-grasp: K rectangles with confidences, winner-takes-all loss, the most confident "
                        "served (the model config's hypotheses; default 1, the plain net)")
    p.add_argument("--model-config", type=json.loads, default={}, dest="model",
                   help='architecture overrides as JSON, e.g. \'{"width_mult": 0.125}\'')
    p.add_argument("--backbone-weights", default=None,
                   help="ImageNet weights for the front: 'imagenet' (the Lite0 wheel, for trunk/backbone lite0) "
                        "or a torchvision VGG-19 state-dict file")
    p.add_argument("--init", default=None, help="fine-tune: start from this checkpoint's weights and anchors")
    p.add_argument("--freeze-layers", type=int, default=d.freeze_layers,
                   help="with --backbone-weights: leading VGG-19 modules, or Lite0 units (1 = the stem, "
                        "then one per block), kept frozen")
    p.add_argument("--threads", type=int, default=None, help=f"default {d.threads} (torch's); objdet {od.threads}")
    p.add_argument("--max-steps", type=int, default=0, help=argparse.SUPPRESS)
    p.add_argument("--max-samples", type=int, default=0, help=argparse.SUPPRESS)
    p.add_argument("--augment", type=json.loads, default={}, dest="augment_overrides",
                   help='augmentation overrides as JSON, e.g. \'{"scale_range": [0.6, 1.6]}\'')
    p.add_argument("--no-augment", action="store_true", help="disable augmentation")
    p.set_defaults(func=run)


def config_from_args(args: argparse.Namespace) -> TrainConfig:
    """The run's settings from the parsed flags over the model's defaults (augmentation overrides merged in)."""
    from grasp.data.augment import AugmentConfig

    names = {f.name for f in fields(TrainConfig)}
    given = {k: v for k, v in vars(args).items() if k in names and v is not None}
    cfg = replace(TrainConfig.defaults(args.arch), **given)
    if args.no_augment:
        cfg.augment = AugmentConfig.off().to_dict()
    unknown = set(args.augment_overrides) - set(cfg.augment)
    if unknown:
        raise SystemExit(f"--augment: unknown field(s) {sorted(unknown)}; known: {sorted(cfg.augment)}")
    cfg.augment = {**cfg.augment, **args.augment_overrides}
    if args.hypotheses is not None:
        cfg.model = {**cfg.model, "hypotheses": args.hypotheses}
    return cfg


def run(args: argparse.Namespace) -> int:
    from grasp.training.train import train

    cfg = config_from_args(args)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")
    result = train(cfg)
    print(json.dumps(result))
    return 0
