"""The shared training loop: the detector's steps through it (the grasp nets' are tests/training/test_train.py),
its checkpoints in the grasp nets' format, resume, the time budget and the schedule."""

from __future__ import annotations

import json
import math
from dataclasses import asdict, replace

import pytest
import torch

from grasp.models import load_checkpoint, save_checkpoint
from grasp.models.objdet import ObjDet
from grasp.training.loop import lr_factor
from grasp.training.train import TrainConfig, train


def _detector(tool_scenes, out, **kw) -> TrainConfig:
    return replace(TrainConfig.defaults("objdet"), **{"data": [str(tool_scenes)], "out": str(out), "epochs": 1,
                                                      "batch_size": 2, "max_steps": 2, **kw})


def _rows(out) -> list[dict]:
    return [json.loads(line) for line in (out / "log.jsonl").read_text().splitlines()]


def test_the_detector_takes_two_steps_and_its_checkpoint_round_trips(tool_scenes, tmp_path, capsys):
    from grasp_cli.main import main as grasp

    cfg = _detector(tool_scenes, tmp_path / "run")
    assert grasp(["train", "--model", "objdet", "--data", str(tool_scenes), "--out", cfg.out, "--epochs", "1",
                  "--batch-size", "2", "--max-steps", "2"]) == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert result["epochs"] == 1 and result["train_scenes"] == 4 and not math.isnan(result["best_map50"])
    (row,) = _rows(tmp_path / "run")
    assert row["step"] == 2 and row["epoch"] == 1 and row["loss_total"] > 0
    assert {"loss_obj", "loss_box", "loss_cls", "val_map50", "val_ap50", "val_map50_by_data", "lr"} <= set(row)
    raw = torch.load(tmp_path / "run" / "last.pt", weights_only=True)  # weights only, the grasp nets' keys
    assert raw["arch"] == "objdet" and raw["train_config"] == asdict(cfg) and raw["epoch"] == 0
    assert raw["optimizer"]["state"] and [h["step"] for h in raw["history"]] == [2]
    assert raw["metrics"]["map50"] == row["val_map50"]  # the metrics its log row records
    model, _ = load_checkpoint(tmp_path / "run" / "last.pt")
    assert isinstance(model, ObjDet)
    save_checkpoint(tmp_path / "again.pt", model, **{k: raw[k] for k in ("train_config", "metrics", "epoch")})
    again, ckpt = load_checkpoint(tmp_path / "again.pt")
    assert ckpt["train_config"] == asdict(cfg)
    for name, value in model.state_dict().items():
        assert torch.equal(again.state_dict()[name], value), name
    best, _ = load_checkpoint(tmp_path / "run" / "best.pt")  # the only epoch is the best one
    assert all(torch.equal(best.state_dict()[n], v) for n, v in model.state_dict().items())
    assert (tmp_path / "run" / "curves.png").stat().st_size > 0


def test_the_detector_resumes_from_its_last_epoch(tool_scenes, tmp_path):
    cfg = _detector(tool_scenes, tmp_path, max_steps=0)
    train(cfg, progress=False)
    first, _ = load_checkpoint(tmp_path / "last.pt")
    train(replace(cfg, epochs=2), progress=False)
    assert [(r["epoch"], r["step"]) for r in _rows(tmp_path)] == [(1, 2), (2, 4)]
    second, ckpt = load_checkpoint(tmp_path / "last.pt")
    assert ckpt["epoch"] == 1 and len(ckpt["history"]) == 2
    assert not torch.equal(first.state_dict()["cls.1.weight"], second.state_dict()["cls.1.weight"])


def test_a_spent_time_budget_stops_the_run_after_validating(tool_scenes, tmp_path):
    train(_detector(tool_scenes, tmp_path, epochs=3, max_steps=0, time_limit_s=1e-9), progress=False)
    (row,) = _rows(tmp_path)
    assert row["step"] == 0 and (tmp_path / "last.pt").exists()


def test_warm_up_then_cosine_by_steps_or_by_the_time_budget():
    assert lr_factor(0, 100, 10) == pytest.approx(0.1) and lr_factor(9, 100, 10) == pytest.approx(1.0)
    assert lr_factor(10, 100, 10) == pytest.approx(1.0)
    assert lr_factor(55, 100, 10) == pytest.approx(0.5)  # half-way through the steps after warm-up
    assert lr_factor(99, 100, 10) < 1e-3
    assert lr_factor(10, 100, 10, elapsed=0.5) == pytest.approx(0.5)  # the budget is further on than the steps
    assert lr_factor(55, 100, 10, elapsed=0.1) == pytest.approx(0.5)  # and here the steps are
    assert lr_factor(20, 100, 10, elapsed=2.0) == pytest.approx(0.0)
