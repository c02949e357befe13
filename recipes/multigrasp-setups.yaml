# The one-pass multi-grasp net for any camera (multi-grasp v11; issue 29; docs/MODELS.md "Multi-grasp v11"):
# v10 (`multi`, calibration dropped) fine-tuned on scenes of the `wide` setup family (sim.setups: cameras 0.25-0.9 m
# above the table, tilted up to 25 degrees, 40-65 degree lenses, 224-400 px frames, objects x0.4-2.5, friction
# 0.2-1.0, tinted light; each frame scaled by its cell's calibration, off by up to 10 %, as the service frames a
# camera's), labelled by executing v10's own top grasps and antipodal ones, beside the shared scenes and Cornell's
# crops. Opening 1.3 (v10's); the score calibrated on validation trials pooled over the nominal and wide setups;
# chosen against v10 on validation objects of both; the figures on held-out objects, with the `high-tilt` family
# (higher and more tilted than any training camera) held out from every choice.
# A candidate, not shipped: v11 lost its validation choice to v10 (pooled validation 77.8 % against 78.6 %;
# docs/HISTORY.md "Multi-grasp v11"), so its ship stage refuses it. The next setup run starts from here.
# Run: grasp recipe run recipes/multigrasp-setups.yaml   (about 41 min on 2 cores; docs/RECIPES.md)
name: multigrasp-setups
model: multigrasp
version: 11
parent: models/checkpoints/multigrasp-v10.pt   # multi-grasp v10 (recipes/multigrasp-distilled.yaml's model)
data:
  - {path: ../shared/data/sim-scenes, repeat: 1}
  - {stage: generate, repeat: 2}
  - {path: ../shared/data/cornell-crops, repeat: 1}
parity: ../shared/data/cornell-crops
splits:
  cornell: object
  training: training       # sim.objects.OBJECT_SPLITS: the generated scenes' objects
  validation: validation   # calibration trials and the choice
  held-out: held-out       # the figures only
stages:
  generate:
    proposer: {checkpoint: models/checkpoints/multigrasp-v10.pt, version: 10}
    setup: wide
    scenes: 1200
    min-objects: 1
    max-objects: 5
    objects: training
    seed: 11
    antipodal: 4
    random: 1
    model-grasps: 4
    smoke: {scenes: 2, workers: 1, quiet: true}
  train:
    reset-init: true   # validation during training measures the raw outputs
    lr: 2.0e-4
    epochs: 2
    warmup-epochs: 0.1
    augment: {scale_range: [0.6, 1.6], mirror: 0.5}
    threads: 2
    seed: 0
    smoke: {epochs: 1, max-steps: 2, max-samples: 16, batch-size: 4}
  calibrate:
    opening: 1.3
    trials: {objects: validation, seed: 101, single: 60, clutter: 10, ranks: 5, setups: [null, wide]}
    smoke:
      trials: {objects: validation, seed: 102, single: 8, clutter: 0, ranks: 3, setups: [null, wide]}
  export:
    file: multigrasp.onnx
  choose:
    # validation objects, seeds 100-102, the nominal camera and the wide family pooled: the best mean of single and
    # clutter attempt success, against v10 (the `multi` it would replace)
    against:
      v10: {checkpoint: models/checkpoints/multigrasp-v10.pt}
    objects: validation
    seeds: [100, 101, 102]
    single: 60
    clutter: 10
    baselines: none
    physics: randomised
    setups: [null, wide]
    smoke: {seeds: [100], single: 2, clutter: 1}
  evaluate:
    # held-out objects, seeds 1-4, beside v10, v8 (`multi-avg`) and the mask heuristic on the same scenes: the nominal
    # camera and the held-out high-tilt family (never used to choose)
    against:
      v10: {checkpoint: models/checkpoints/multigrasp-v10.pt}
      v8: {checkpoint: models/checkpoints/multigrasp-v8.pt, symmetries: all}
    objects: held-out
    seeds: [1, 2, 3, 4]
    single: 30
    clutter: 5
    baselines: heuristic
    physics: randomised
    setups: [null, high-tilt]
    cornell: {}
    smoke: {seeds: [1], single: 2, clutter: 0, baselines: none, against: {}, cornell: {val-fraction: 0.02}}
  ship:
    role: grasp
    alias: multi
    figures:
      doc: docs/MODELS.md#multi-grasp-v11
      measured_in: results/setups
      gflops_per_image: "0.49"
