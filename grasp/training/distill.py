"""Distillation of a symmetry-averaged multi-grasp teacher into a one-pass student (issue 29).

The teacher is a multi-grasp checkpoint averaged over the square's symmetries
(:class:`~grasp.models.multigrasp.SymmetryAveraged`, what ``multi-avg`` serves); on every batch it looks at the
very augmented view the student sees, and the student learns its averaged raw heads as soft targets beside the
labels: the score map by binary cross-entropy against the teacher's probabilities (every anchor of every patch),
the offsets by smooth-L1 weighted by the teacher's probability (a patch the teacher finds no grasp in teaches no
rectangle), and which anchor ranks first by a listwise term (the KL divergence of the softmax over an image's
anchors).  The teacher runs in onnxruntime: on 2 CPU cores its eight views cost about 2.3 s a batch of 32,
against about 8 s in torch (eager, the same threads).
"""

from __future__ import annotations

import logging
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from grasp.losses import wrap_angle
from grasp.models import load_checkpoint
from grasp.models.multigrasp import MultiGraspNet, SymmetryAveraged
from grasp.models.onnx_graph import trace_to_onnx
from grasp.models.symmetry import parse_symmetries
from grasp.onnx_contract import INPUT_NAME, open_session
from grasp.training.losses import SMOOTH_L1_BETA

log = logging.getLogger("grasp.train")

TEACHER_OUTPUTS = ("logits", "offsets")


@dataclass
class TeacherConfig:
    """``TrainConfig.teacher``: the teacher checkpoint, its views and the weights of the soft terms."""

    checkpoint: str
    symmetries: str = "all"  # grasp.models.symmetry.parse_symmetries
    w_score: float = 1.0
    w_offsets: float = 1.0
    w_rank: float = 0.0  # the listwise term: which anchor ranks first (what top-1 and the served grasp are)
    temperature: float = 1.0  # of the listwise term's softmax over an image's anchors
    threads: int = 0  # onnxruntime intra-op threads; 0 = its default


class Teacher:
    """Images (Tensor[B, 3, S, S], RGB 0..255) -> the averaged raw heads: logits (B, NA, G, G), offsets
    (B, NA, 5, G, G), as torch tensors without gradient.  Its anchors must be the student's."""

    def __init__(self, cfg: TeacherConfig) -> None:
        model, _ = load_checkpoint(cfg.checkpoint)
        if not isinstance(model, MultiGraspNet):
            raise ValueError(f"teacher {cfg.checkpoint} is not a multi-grasp checkpoint")
        self.config = model.config
        averaged = SymmetryAveraged(model.eval(), parse_symmetries(cfg.symmetries))
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "teacher.onnx"
            trace_to_onnx(averaged, model.config.input_size, path, TEACHER_OUTPUTS)
            self.session = open_session(path, intra_op_threads=cfg.threads)
        log.info("teacher %s averaged over %d views (onnxruntime)", cfg.checkpoint, len(averaged.symmetries))

    def __call__(self, images: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        x = np.ascontiguousarray(images.detach().cpu().numpy(), dtype=np.float32)
        logits, offsets = self.session.run(list(TEACHER_OUTPUTS), {INPUT_NAME: x})
        return torch.from_numpy(logits).to(images.device), torch.from_numpy(offsets).to(images.device)


def check_compatible(teacher: Teacher, student: MultiGraspNet) -> None:
    """ValueError unless the teacher's grid and anchors are the student's (soft targets are anchor for anchor)."""
    t, s = teacher.config, student.config
    if t.input_size != s.input_size or t.stride != s.stride or not np.allclose(t.anchors, s.anchors):
        raise ValueError("the teacher's input size, stride and anchors must be the student's "
                         f"({t.input_size}/{t.stride}/{t.anchors} against {s.input_size}/{s.stride}/{s.anchors})")


def distill_loss(logits: torch.Tensor, offsets: torch.Tensor, t_logits: torch.Tensor, t_offsets: torch.Tensor,
                 cfg: TeacherConfig) -> dict[str, torch.Tensor]:
    """The soft terms ``kd_score``, ``kd_reg`` and, with ``w_rank``, ``kd_rank`` (scalars).

    ``kd_score`` is a mean over every anchor, mostly background the teacher is sure of, so it hardly moves the
    few anchors that compete for first place; ``kd_rank`` does: the KL divergence from the teacher's softmax over
    an image's anchors (logits / ``temperature``) to the student's, times the temperature squared.

    Args:
        logits, t_logits (Tensor[B, NA, G, G]): the student's and the teacher's score logits.
        offsets, t_offsets (Tensor[B, NA, 5, G, G]): their offsets (angle offsets compared wrapped).
    """
    p = torch.sigmoid(t_logits)
    score = F.binary_cross_entropy_with_logits(logits, p)
    diff = torch.cat([offsets[:, :, :4] - t_offsets[:, :, :4], wrap_angle(offsets[:, :, 4:] - t_offsets[:, :, 4:])], 2)
    per_anchor = F.smooth_l1_loss(diff, torch.zeros_like(diff), beta=SMOOTH_L1_BETA, reduction="none").mean(2)
    reg = (per_anchor * p).sum() / p.sum().clamp_min(1e-6)
    terms = {"kd_score": cfg.w_score * score, "kd_reg": cfg.w_offsets * reg}
    if cfg.w_rank:
        t = cfg.temperature
        student, teacher = (F.log_softmax(x.flatten(1) / t, 1) for x in (logits, t_logits))
        kl = F.kl_div(student, teacher, log_target=True, reduction="batchmean")
        terms["kd_rank"] = cfg.w_rank * kl * t * t
    return terms

