# Multi-grasp v4 (`multi` until v10 replaced it; kept as v8's parent; docs/HISTORY.md "multi-grasp v4", docs/MODELS.md):
# multi-grasp v3 fine-tuned on the shared physics-labelled sim scenes (successes +1, failures -1) mixed with
# the Cornell crops, its opening scale chosen and its score calibrated on validation objects only.
# Run: grasp recipe run recipes/multigrasp.yaml   (about 1 h 15 min on 2 cores; docs/RECIPES.md)
name: multigrasp
model: multigrasp
version: 4
parent: models/checkpoints/multigrasp-v3.pt   # recipes/multigrasp-base.yaml's model
data:
  - {path: ../shared/data/sim-scenes, repeat: 2}
  - {path: ../shared/data/cornell-crops, repeat: 1}
parity: ../shared/data/cornell-crops   # the images of every export's parity check
splits:
  cornell: object          # grasp.data.splits: Cornell's validation during training
  validation: validation   # sim.objects.OBJECT_SPLITS: where the opening scale and the score map are chosen
  held-out: held-out       # the figures only
stages:
  train:
    lr: 5.0e-4
    epochs: 3
    warmup-epochs: 0.1
    augment: {scale_range: [0.6, 1.6]}
    threads: 1
    seed: 0
    smoke: {epochs: 1, max-steps: 2, max-samples: 16, batch-size: 4, threads: 2}
  calibrate:
    # the opening scale: validation trials in the simulation and in the simulated cell, one rule
    # (scripts/opening_sweep.py, opening_sweep_cell.sh, opening_choice.py; both on the validation split); then the score's Platt fit on
    # ranks 1..5 of validation scenes, another seed than the sweep's
    opening: {scales: [1.0, 1.15, 1.3, 1.45, 1.6], seed: 100, single: 120, clutter: 30, cell: true}
    trials: {objects: validation, seed: 101, single: 100, clutter: 20, ranks: 5}
    smoke:
      opening: {scales: [1.0, 1.3], seed: 100, single: 2, clutter: 1, cell: false}
      trials: {objects: validation, seed: 101, single: 6, clutter: 0, ranks: 3}
  export:
    file: multigrasp.onnx
  evaluate:
    # held out: objects 900-999, seeds 1-4, beside the mask heuristic; Cornell's rectangle metric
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
