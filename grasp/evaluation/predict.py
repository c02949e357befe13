"""Predictors (torch checkpoint or ONNX file) and dataset evaluation with the rectangle metric."""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np

from grasp.evaluation.metrics import topk_accuracy
from grasp.onnx_contract import CPU, INPUT_NAME, OUTPUT_NAMES, Placement, open_session
from grasp.postprocess import rank_grasps

EVAL_BATCH = 32
EVAL_TOP_K = 5


class TorchPredictor:
    """Runs a grasp network in torch: images (N, S, S, 3) uint8 -> rects (N, K, 5), scores (N, K)."""

    def __init__(self, model, device=None) -> None:
        import torch

        self.torch, self.model = torch, model
        self.device = device or next(model.parameters()).device
        self.input_size = int(model.config.input_size)

    def __call__(self, images: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        torch = self.torch
        was_training = self.model.training
        self.model.eval()
        with torch.no_grad():
            x = torch.from_numpy(np.ascontiguousarray(images)).permute(0, 3, 1, 2).float().to(self.device)
            rects, scores = self.model.predict(x)
        self.model.train(was_training)
        return rects.cpu().numpy(), scores.cpu().numpy()


class OnnxPredictor:
    """Runs an exported ONNX model with onnxruntime, same call signature as :class:`TorchPredictor`.

    ``placement`` (default: CPU, fp32) picks provider, device and precision (:mod:`grasp.onnx_contract`).
    """

    def __init__(self, path: str, threads: int = 0, placement: Placement = CPU, max_batch: int = EVAL_BATCH) -> None:
        self.placement = placement
        self.session = open_session(path, placement, threads, max_batch)
        self.metadata = dict(self.session.get_modelmeta().custom_metadata_map)
        self.input_size = int(self.metadata.get("input_size", self.session.get_inputs()[0].shape[-1]))

    def __call__(self, images: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x = np.ascontiguousarray(np.asarray(images).transpose(0, 3, 1, 2), dtype=np.float32)
        rects, scores = self.session.run(list(OUTPUT_NAMES), {INPUT_NAME: x})
        return rects, scores


def predict_ranked(predictor, images: Sequence[np.ndarray], top_k: int = EVAL_TOP_K,
                   batch: int = EVAL_BATCH) -> list[tuple[np.ndarray, np.ndarray]]:
    """Ranked (rects (k, 5), scores (k,)) per image, in network-input pixels."""
    out = []
    for i in range(0, len(images), batch):
        rects, scores = predictor(np.stack(images[i : i + batch]))
        for r, s in zip(rects, scores, strict=True):
            ranked = rank_grasps(r, s, top_k=top_k)
            out.append((ranked.rects, ranked.scores))
    return out


def evaluate_predictor(predictor, images: Sequence[np.ndarray], gts: Sequence[np.ndarray],
                       overlap: str = "iou") -> dict[str, float]:
    """Top-1 / top-5 rectangle-metric accuracy and images/s (inference + post-processing)."""
    t0 = time.perf_counter()
    ranked = predict_ranked(predictor, images)
    dt = time.perf_counter() - t0
    acc = topk_accuracy([r for r, _ in ranked], gts, (1, EVAL_TOP_K), overlap)
    return {**acc, "images_per_s": len(images) / dt if dt > 0 else float("inf")}
