# The shipped single-grasp net `single` (single-grasp v3; docs/HISTORY.md "single-grasp v3", docs/MODELS.md):
# the ImageNet EfficientNet-Lite0 front (its first 9 units frozen) regressing one rectangle with the MSE loss,
# 2 epochs on the Cornell crops, the epoch chosen on Cornell's object-wise validation split.
# Run: grasp recipe run recipes/singlegrasp.yaml   (about 15 min on 2 cores; docs/RECIPES.md)
name: singlegrasp
model: singlegrasp
version: 3
data:
  - ../shared/data/cornell-crops
parity: ../shared/data/cornell-crops
splits:
  cornell: object   # grasp.data.splits
stages:
  train:
    model-config: {backbone: lite0}
    backbone-weights: imagenet
    freeze-layers: 9
    loss: mse
    lr: 1.0e-3
    epochs: 2
    warmup-epochs: 0.3
    threads: 1
    seed: 0
    smoke: {epochs: 1, max-steps: 2, max-samples: 16, batch-size: 4, threads: 2}
  export:
    file: singlegrasp.onnx
  evaluate:
    cornell: {}
    smoke: {cornell: {val-fraction: 0.02}}
  ship:
    role: single-grasp
    alias: single
    checkpoint: false   # none is kept (docs/MODELS.md)
