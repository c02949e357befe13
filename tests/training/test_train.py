"""A few real training steps on real Cornell crops: checkpoints, resume, logs, DDP with torchrun."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from dataclasses import asdict
from pathlib import Path

import pytest
import torch

from grasp.training.train import TrainConfig, train

CORNELL = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "cornell-crops"
needs_cornell = pytest.mark.skipif(not CORNELL.is_dir(), reason=f"Cornell crops not found at {CORNELL}")

TINY = {"stem_width": 8, "widths": [8, 16, 16], "res_blocks": [0, 1, 0]}


def _cfg(tmp_path: Path, arch: str, **kw) -> TrainConfig:
    model = TINY if arch == "multigrasp" else {"width_mult": 0.0625, "hidden": 16}
    return TrainConfig(arch=arch, data=[str(CORNELL)], epochs=2, batch_size=4, max_samples=8, out=str(tmp_path),
                       num_anchors=3, model=dict(model), threads=1, **kw)


@needs_cornell
@pytest.mark.parametrize("arch,loss,hypotheses", [("multigrasp", "iou", 1), ("singlegrasp", "iou", 1),
                                                   ("singlegrasp", "mse", 1), ("singlegrasp", "mse", 3)])
def test_training_writes_checkpoints_logs_and_plot(tmp_path, arch, loss, hypotheses):
    cfg = _cfg(tmp_path, arch, loss=loss)
    if hypotheses > 1:
        cfg.model["hypotheses"] = hypotheses
    result = train(cfg)
    assert result["epochs"] == 2
    rows = [json.loads(line) for line in (tmp_path / "log.jsonl").read_text().splitlines()]
    assert [r["epoch"] for r in rows] == [1, 2]
    assert all(0 <= r["val_top1"] <= 1 and r["loss_total"] > 0 for r in rows)
    if hypotheses > 1:  # the winner-takes-all regression and the confidence both logged
        assert all(r["loss_conf"] > 0 and r["loss_reg"] > 0 for r in rows)
    ckpt = torch.load(tmp_path / "best.pt", weights_only=True)
    assert ckpt["train_config"] == asdict(cfg) and ckpt["arch"] == arch
    if arch == "multigrasp":
        assert len(ckpt["config"]["anchors"]) == 3
    else:
        assert ckpt["config"]["hypotheses"] == hypotheses
    assert (tmp_path / "curves.png").stat().st_size > 1000


@needs_cornell
def test_resume_continues_from_the_last_epoch(tmp_path):
    cfg = _cfg(tmp_path, "multigrasp")
    cfg.epochs = 1
    train(cfg)
    cfg.epochs = 2
    train(cfg)
    rows = [json.loads(line) for line in (tmp_path / "log.jsonl").read_text().splitlines()]
    assert [r["epoch"] for r in rows] == [1, 2]
    assert torch.load(tmp_path / "last.pt", weights_only=True)["epoch"] == 1


@needs_cornell
def test_distributed_data_parallel_with_two_cpu_processes(tmp_path):
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node=2",
           "-m", "grasp_cli.main", "train", "--model", "multigrasp", "--data", str(CORNELL),
           "--epochs", "1", "--batch-size", "2", "--max-samples", "8", "--num-anchors", "3",
           "--threads", "1", "--out", str(tmp_path), "--model-config", json.dumps(TINY)]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=env)
    assert proc.returncode == 0, proc.stderr[-3000:]
    ckpt = torch.load(tmp_path / "last.pt", weights_only=True)
    # 8 samples, 2 ranks, batch 2 per rank -> 2 steps per epoch
    assert ckpt["history"][0]["step"] == 2


@needs_cornell
def test_init_fine_tunes_from_a_checkpoint_and_refuses_another_arch(tmp_path):
    first = _cfg(tmp_path / "a", "multigrasp")
    first.epochs = 1
    train(first)
    start = torch.load(tmp_path / "a" / "best.pt", weights_only=True)
    tuned = _cfg(tmp_path / "b", "multigrasp", init=str(tmp_path / "a" / "best.pt"))
    tuned.epochs = 1
    train(tuned)
    after = torch.load(tmp_path / "b" / "best.pt", weights_only=True)
    assert after["config"]["anchors"] == start["config"]["anchors"]
    assert any(not torch.equal(after["state_dict"][k], v) for k, v in start["state_dict"].items())
    wrong = _cfg(tmp_path / "c", "singlegrasp", init=str(tmp_path / "a" / "best.pt"))
    with pytest.raises(ValueError, match="multigrasp checkpoint"):
        train(wrong)


@needs_cornell
def test_data_repeat_oversamples_one_root_and_is_checked(tmp_path):
    from grasp.training.train import _load_splits

    cfg = _cfg(tmp_path, "multigrasp", data_repeat=[3])
    once, _ = _load_splits(_cfg(tmp_path, "multigrasp"), 224)
    thrice, val = _load_splits(cfg, 224)
    assert len(thrice) == 3 * len(once) > 0 and thrice.ids == once.ids * 3
    assert thrice.images[0] is thrice.images[len(once)]  # shared, not copied
    assert len(val) == len(_load_splits(_cfg(tmp_path, "multigrasp"), 224)[1])  # validation is not repeated
    for bad in ([0], [1, 2]):
        with pytest.raises(ValueError, match="data_repeat"):
            _load_splits(_cfg(tmp_path, "multigrasp", data_repeat=bad), 224)


@needs_cornell
def test_lite0_recipe_loads_imagenet_weights_and_resumes_with_its_frozen_layers(tmp_path):
    from grasp.models import load_checkpoint
    from grasp.models.efficientnet_lite import lite0_weights_path

    cfg = TrainConfig(arch="multigrasp", data=[str(CORNELL)], epochs=1, batch_size=4, max_samples=8,
                      out=str(tmp_path), model={"trunk": "lite0", "head_width": 16}, backbone_weights="imagenet",
                      freeze_layers=5, anchor_design="angles", ignore_radius=1, threads=1)
    train(cfg)
    model, ckpt = load_checkpoint(tmp_path / "last.pt")
    assert ckpt["config"]["frozen_layers"] == 5 and ckpt["normalization"]["mean"] == [127.0] * 3
    anchors = ckpt["config"]["anchors"]
    assert len({(w, h) for w, h, _ in anchors}) == 1 and len(anchors) == cfg.num_anchors
    # the frozen stem still holds the ImageNet weights after training; an unfrozen block moved
    imagenet = torch.load(lite0_weights_path(), weights_only=True)
    lite = model.trunk[1]
    assert torch.equal(lite._conv_stem.weight, imagenet["_conv_stem.weight"])
    assert not torch.equal(lite._blocks[10]._project_conv.weight, imagenet["_blocks.10._project_conv.weight"])
    assert not lite._conv_stem.weight.requires_grad
