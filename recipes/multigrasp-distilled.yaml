# The one-pass multi-grasp net distilled from `multi-avg` (multi-grasp v10; issue 29; docs/MODELS.md "Multi-grasp v10"):
# v8's own weights (calibration dropped) trained on one view at a time, the teacher -- v8 averaged over the
# square's eight symmetries (what `multi-avg` serves) -- looking at the very augmented view the student sees; its
# averaged score map and offsets are soft targets beside the labels, and its ranking of an image's anchors a
# listwise one (grasp.training.distill). The augmentation
# mirrors half of the images, so the student sees all eight symmetries. The opening scale chosen as v4's was
# (validation trials in the simulation and the cell), the score calibrated on validation trials; chosen against
# v4 (the one-pass `multi` it replaces) on validation objects.
# Run: grasp recipe run recipes/multigrasp-distilled.yaml   (about 47 min on 2 cores; docs/RECIPES.md)
name: multigrasp-distilled
model: multigrasp
version: 10
parent: models/checkpoints/multigrasp-v8.pt   # multi-grasp v8 (recipes/multigrasp-avg.yaml's model)
data:
  - {path: ../shared/data/sim-scenes, repeat: 2}
  - {path: ../shared/data/cornell-crops, repeat: 1}
parity: ../shared/data/cornell-crops
splits:
  cornell: object
  validation: validation   # sim.objects.OBJECT_SPLITS: calibration trials and the choice
  held-out: held-out       # the figures only
stages:
  train:
    reset-init: true   # validation during training measures the raw outputs
    teacher: {checkpoint: models/checkpoints/multigrasp-v8.pt, symmetries: all, w_score: 1.0, w_offsets: 1.0,
              w_rank: 1.0, temperature: 1.0, threads: 2}
    lr: 3.0e-4
    epochs: 2
    warmup-epochs: 0.1
    augment: {scale_range: [0.6, 1.6], mirror: 0.5}
    threads: 2
    seed: 0
    smoke: {epochs: 1, max-steps: 2, max-samples: 16, batch-size: 4}
  calibrate:
    # the opening scale by v4's rule (recipes/multigrasp.yaml): validation trials in the simulation and in the
    # simulated cell; then the score's Platt fit on ranks 1..5 of validation scenes, another seed than the sweep's
    opening: {scales: [1.0, 1.15, 1.3, 1.45, 1.6], seed: 100, single: 120, clutter: 30, cell: true}
    trials: {objects: validation, seed: 101, single: 100, clutter: 20, ranks: 5}
    smoke:
      opening: {scales: [1.0, 1.3], seed: 100, single: 2, clutter: 1, cell: false}
      trials: {objects: validation, seed: 102, single: 8, clutter: 0, ranks: 3}  # a Platt fit needs spread
  export:
    file: multigrasp.onnx
  choose:
    # validation objects, seeds 100-102: the best mean of single and clutter attempt success, against the one-pass
    # model it replaces as `multi` (v4). v8 (`multi-avg`, eight passes) measured beside it on the same seeds stays
    # better (results/distillation/validation-choice-v10-v4-v8.json), so `multi-avg` stays shipped as an option.
    against:
      v4: {checkpoint: models/checkpoints/multigrasp-v4.pt}
    objects: validation
    seeds: [100, 101, 102]
    single: 120
    clutter: 30
    baselines: none
    physics: randomised
    smoke: {seeds: [100], single: 2, clutter: 1}
  evaluate:
    objects: held-out
    seeds: [1, 2, 3, 4]
    single: 30
    clutter: 5
    baselines: heuristic
    physics: randomised
    cornell: {}
    smoke: {seeds: [1], single: 2, clutter: 0, baselines: none, cornell: {val-fraction: 0.02}}
  ship:
    role: grasp
    alias: multi
    figures:
      doc: docs/MODELS.md#multi-grasp-v10-shipped-as-multi-the-default-multi-avg-distilled-into-one-pass
      measured_in: results/distillation   # the evaluate stage's reports, committed
      gflops_per_image: "0.49"
