"""grasp.training.distill: the onnxruntime teacher is the torch average, the soft terms pull towards it, and a
distilling run trains on real Cornell crops."""

from __future__ import annotations

import json
import math

import pytest
import torch

from grasp.models import save_checkpoint
from grasp.models.multigrasp import MultiGraspConfig, MultiGraspNet, SymmetryAveraged
from grasp.training.distill import Teacher, TeacherConfig, check_compatible, distill_loss
from grasp.training.train import train

from .test_train import TINY, _cfg, needs_cornell

ANCHORS = [[30.0, 15.0, -math.pi / 4], [30.0, 15.0, math.pi / 4]]  # closed under the eight symmetries
SIZE = 64


def _checkpoint(path, anchors=ANCHORS, seed=0):
    torch.manual_seed(seed)
    net = MultiGraspNet(MultiGraspConfig(input_size=SIZE, anchors=anchors, **TINY))
    for p in net.offset_head.parameters():  # zero-initialised: give the offsets something to average
        torch.nn.init.normal_(p, std=0.1)
    save_checkpoint(path, net.eval(), arch="multigrasp")
    return net


def test_the_teacher_is_the_symmetry_average_of_its_checkpoint(tmp_path):
    net = _checkpoint(tmp_path / "t.pt")
    teacher = Teacher(TeacherConfig(checkpoint=str(tmp_path / "t.pt")))
    images = torch.rand(3, 3, SIZE, SIZE) * 255
    logits, offsets = teacher(images)
    with torch.no_grad():
        want_logits, want_offsets = SymmetryAveraged(net)(images)
        alone_logits, _ = net(images)
    torch.testing.assert_close(logits, want_logits, atol=1e-4, rtol=1e-4)
    torch.testing.assert_close(offsets, want_offsets, atol=1e-4, rtol=1e-4)
    assert not torch.allclose(logits, alone_logits, atol=1e-3)  # eight views, not one


def test_a_teacher_with_other_anchors_is_refused(tmp_path):
    _checkpoint(tmp_path / "t.pt")
    student = MultiGraspNet(MultiGraspConfig(input_size=SIZE, anchors=[[20.0, 10.0, 0.0]], **TINY))
    with pytest.raises(ValueError, match="anchors must be the student's"):
        check_compatible(Teacher(TeacherConfig(checkpoint=str(tmp_path / "t.pt"))), student)


def test_the_soft_terms_are_stationary_at_the_teacher_and_weighted_by_its_confidence():
    cfg = TeacherConfig(checkpoint="unused")
    t_logits = torch.randn(2, 3, 4, 4)
    t_offsets = torch.randn(2, 3, 5, 4, 4)
    logits = t_logits.clone().requires_grad_()
    offsets = t_offsets.clone().requires_grad_()
    terms = distill_loss(logits, offsets, t_logits, t_offsets, cfg)
    sum(terms.values()).backward()
    assert logits.grad.abs().max() < 1e-6 and terms["kd_reg"] == 0  # BCE's gradient sigmoid(l) - p is 0 there
    # an offset error where the teacher is sure costs more than the same error where it sees no grasp
    sure, unsure = t_logits.clone(), t_logits.clone()
    sure[0, 0, 0, 0], unsure[0, 0, 0, 0] = 8.0, -8.0
    moved = t_offsets.clone()
    moved[0, 0, :, 0, 0] += 1.0
    assert (distill_loss(t_logits, moved, sure, t_offsets, cfg)["kd_reg"]
            > 10 * distill_loss(t_logits, moved, unsure, t_offsets, cfg)["kd_reg"])
    # angle offsets are compared wrapped: a half turn is no error
    turned = t_offsets.clone()
    turned[:, :, 4] += torch.pi
    assert distill_loss(t_logits, turned, t_logits, t_offsets, cfg)["kd_reg"] < 1e-6
    weighted = distill_loss(t_logits + 1, t_offsets, t_logits, t_offsets, TeacherConfig("unused", w_score=2.0))
    assert weighted["kd_score"] == pytest.approx(2 * distill_loss(t_logits + 1, t_offsets, t_logits, t_offsets,
                                                                  cfg)["kd_score"].item())


@needs_cornell
def test_a_distilling_run_logs_the_soft_terms_and_saves_its_teacher_in_the_config(tmp_path):
    first = _cfg(tmp_path / "teacher", "multigrasp", anchor_design="angles")
    first.epochs, first.num_anchors = 1, 2  # at -45 and 45 degrees: closed under the eight symmetries
    train(first)
    teacher = {"checkpoint": str(tmp_path / "teacher" / "best.pt"), "symmetries": "all"}
    cfg = _cfg(tmp_path / "student", "multigrasp", init=teacher["checkpoint"], teacher=teacher,
               augment={**first.augment, "mirror": 0.5})
    cfg.epochs = 1
    train(cfg)
    row = json.loads((tmp_path / "student" / "log.jsonl").read_text().splitlines()[0])
    assert row["loss_kd_score"] > 0 and row["loss_kd_reg"] >= 0
    assert row["loss_total"] == pytest.approx(sum(v for k, v in row.items() if k.startswith("loss_")
                                                  and k != "loss_total"), rel=1e-4)
    saved = torch.load(tmp_path / "student" / "best.pt", weights_only=True)["train_config"]
    assert saved["teacher"] == teacher and saved["augment"]["mirror"] == 0.5
    with pytest.raises(ValueError, match="distils a multi-grasp net"):
        train(_cfg(tmp_path / "single", "singlegrasp", teacher=teacher))


def test_the_listwise_term_ranks_an_images_anchors_like_the_teacher():
    cfg = TeacherConfig(checkpoint="unused", w_rank=1.0)
    t_logits = torch.randn(2, 3, 4, 4)
    t_offsets = torch.zeros(2, 3, 5, 4, 4)

    def rank(logits: torch.Tensor, c: TeacherConfig = cfg) -> float:
        return distill_loss(logits, t_offsets, t_logits, t_offsets, c)["kd_rank"].item()

    assert rank(t_logits) == pytest.approx(0.0, abs=1e-6)
    assert rank(t_logits + 3.0) == pytest.approx(0.0, abs=1e-5)  # a ranking: the level is kd_score's business
    swapped = t_logits.clone()
    first = t_logits[0].flatten().argmax()
    last = t_logits[0].flatten().argmin()
    flat = swapped[0].view(-1)
    flat[first], flat[last] = t_logits[0].flatten()[last], t_logits[0].flatten()[first]
    assert rank(swapped) > 0.1
    assert "kd_rank" not in distill_loss(t_logits, t_offsets, t_logits, t_offsets, TeacherConfig("unused"))
