# Multi-grasp v3, the root of the shipped multi-grasp lineage (not served; its checkpoint is kept as
# models/checkpoints/multigrasp-v3.pt, recipes/multigrasp.yaml's parent; docs/HISTORY.md "multi-grasp v3"):
# the ImageNet EfficientNet-Lite0 trunk (its first 5 units frozen) with a 128-channel neck, anchors at even
# angles, 3 epochs on the Cornell crops, the epoch chosen on Cornell's object-wise validation split.
# Run: grasp recipe run recipes/multigrasp-base.yaml   (about 20 min on 2 cores: 17 min of training)
name: multigrasp-base
model: multigrasp
version: 3
data:
  - ../shared/data/cornell-crops
parity: ../shared/data/cornell-crops
splits:
  cornell: object   # grasp.data.splits
stages:
  train:   # grasp.training.train.TrainConfig's defaults are this schedule; the trunk and weights are stated here
    model-config: {trunk: lite0, head_width: 128}
    backbone-weights: imagenet
    freeze-layers: 5
    anchor-design: angles
    lr: 1.0e-3
    epochs: 3
    warmup-epochs: 0.3
    threads: 1
    seed: 0
    smoke: {epochs: 1, max-steps: 2, max-samples: 16, batch-size: 4, threads: 2}
  export:
    file: multigrasp.onnx
  evaluate:
    cornell: {}
    smoke: {cornell: {val-fraction: 0.02}}
