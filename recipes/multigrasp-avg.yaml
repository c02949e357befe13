# The shipped eight-view multi-grasp net `multi-avg` (multi-grasp v8; docs/HISTORY.md "multi-grasp v8"):
# on-policy physics labels -- v7 (v4's weights averaged over the eight symmetries of the input) proposes its own
# top 8 grasps on 1,000 new scenes of training objects, each executed, its outcome a +1 / -1 label -- then v4
# fine-tuned (calibration dropped) on those scenes (twice), the shared scenes and the Cornell crops; v4's opening
# scale 1.3 (the labels store the net's own widths); exported averaged over the eight symmetries, its score
# calibrated on validation trials; chosen against v7 on validation objects.
# Run: grasp recipe run recipes/multigrasp-avg.yaml   (about 1 h 10 min on 2 cores; docs/RECIPES.md)
name: multigrasp-avg
model: multigrasp
version: 8
parent: models/checkpoints/multigrasp-v4.pt   # multi-grasp v4 (recipes/multigrasp.yaml's model)
data:
  - {path: ../shared/data/sim-scenes, repeat: 1}
  - {stage: generate, repeat: 2}
  - {path: ../shared/data/cornell-crops, repeat: 1}
parity: ../shared/data/cornell-crops
splits:
  cornell: object
  training: training       # sim.objects.OBJECT_SPLITS: the on-policy scenes' objects
  validation: validation   # calibration trials and the choice
  held-out: held-out       # the figures only
stages:
  generate:
    proposer: {checkpoint: models/checkpoints/multigrasp-v7.pt, symmetries: all, version: 7}
    scenes: 1000
    min-objects: 1
    max-objects: 5
    objects: training
    seed: 6
    antipodal: 1
    random: 0
    model-grasps: 8
    smoke: {scenes: 2, workers: 1, quiet: true}
  train:
    reset-init: true   # validation during training measures the raw outputs
    lr: 3.0e-4
    epochs: 2
    warmup-epochs: 0.1
    augment: {scale_range: [0.6, 1.6]}
    threads: 2
    seed: 0
    smoke: {epochs: 1, max-steps: 2, max-samples: 16, batch-size: 4}
  calibrate:
    opening: 1.3
    symmetries: all
    trials: {objects: validation, seed: 101, single: 100, clutter: 20, ranks: 5}
    smoke:
      trials: {objects: validation, seed: 102, single: 8, clutter: 0, ranks: 3}  # a Platt fit needs spread
  export:
    file: multigrasp-avg.onnx
    symmetries: all
  choose:
    # validation objects, seeds 100-102, against the proposer: the best mean of single and clutter attempt success
    against: {v7: {checkpoint: models/checkpoints/multigrasp-v7.pt, symmetries: all}}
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
    role: grasp-eight-view
    alias: multi-avg
