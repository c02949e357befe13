"""Parity of a reduced-precision placement (fp16 on TensorRT, CUDA or the CPU) with fp32, on real images.

Stated tolerances (:data:`FP16_TOLERANCE`), checked on the object-wise validation split of the
Cornell crops (``../shared/data/cornell-crops``):

* raw outputs: max |score difference| over every anchor of every image ≤ ``scores``; the
  rectangles of anchors that matter (fp32 score ≥ ``rect_min_score``) within ``rect_px``
  (cx, cy, w, h) and ``theta_rad``;
* decisions: on at least ``top1_agreement`` of the images the fp16 top-1 grasp is correct
  against the fp32 top-1 by the rectangle metric, or is a near-tie that fp32 itself scores
  within ``scores`` of its own top-1 (near-ties flip at any precision);
* accuracy: rectangle-metric top-1 of fp16 within ``accuracy_points`` percentage points of
  fp32's (the issue's 0.5 points), both reported.

Usage (prints a JSON report; exit 1 when outside the tolerance)::

    python -m grasp.evaluation.parity $(python -m grasp.manifest path) --provider tensorrt --precision fp16
    python -m grasp.evaluation.parity --export-split DIR   # the validation split alone, to carry
    python -m grasp.evaluation.parity $(python -m grasp.manifest path) --data DIR --subset all --provider cuda

No torch: onnxruntime sessions through :func:`grasp.onnx_contract.open_session`.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from grasp.evaluation.metrics import correct, topk_accuracy
from grasp.evaluation.predict import EVAL_BATCH, EVAL_TOP_K, OnnxPredictor
from grasp.geometry import angle_diff
from grasp.onnx_contract import CPU, PRECISIONS, PROVIDERS, Placement
from grasp.postprocess import rank_grasps

CORNELL = Path(__file__).resolve().parents[3] / "shared" / "data" / "cornell-crops"
PERCENT = 100.0
CPU_FP16 = Placement(precision="fp16")


@dataclass(frozen=True)
class Tolerance:
    """How far a reduced-precision model may be from fp32 (see the module docstring)."""

    scores: float = 0.02
    rect_px: float = 2.0
    theta_rad: float = 0.05
    rect_min_score: float = 0.1
    top1_agreement: float = 0.98
    accuracy_points: float = 0.5


FP16_TOLERANCE = Tolerance()


def compare_outputs(reference: tuple[np.ndarray, np.ndarray], test: tuple[np.ndarray, np.ndarray],
                    tolerance: Tolerance = FP16_TOLERANCE) -> dict:
    """Raw-output differences of two runs on the same images: rects (N, K, 5), scores (N, K) each."""
    (r_ref, s_ref), (r_test, s_test) = reference, test
    if r_ref.shape != r_test.shape or s_ref.shape != s_test.shape:
        raise ValueError(f"outputs differ in shape: {r_ref.shape}/{s_ref.shape} vs {r_test.shape}/{s_test.shape}")
    score_diff = float(np.abs(s_ref.astype(np.float64) - s_test).max())
    sure = s_ref >= tolerance.rect_min_score
    if sure.any():
        rect_diff = float(np.abs(r_ref[sure][:, :4].astype(np.float64) - r_test[sure][:, :4]).max())
        theta_diff = float(angle_diff(r_ref[sure][:, 4].astype(np.float64), r_test[sure][:, 4]).max())
    else:
        rect_diff = theta_diff = 0.0
    return {"max_score_diff": score_diff, "max_rect_px_diff": rect_diff, "max_theta_rad_diff": theta_diff,
            "anchors_compared": int(sure.sum()),
            "within": {"scores": score_diff <= tolerance.scores, "rect_px": rect_diff <= tolerance.rect_px,
                       "theta_rad": theta_diff <= tolerance.theta_rad}}


def top1_agreement(reference: tuple[np.ndarray, np.ndarray], test: tuple[np.ndarray, np.ndarray],
                   tie_scores: float = FP16_TOLERANCE.scores) -> float:
    """Fraction of images where the test's top-1 grasp agrees with the reference's: correct against it by the
    rectangle metric, or a near-tie: the reference puts that anchor's grasp in the same place (rectangle
    metric) and scores it within ``tie_scores`` of its own best.

    Top-1 is the highest-scoring anchor (what ranking with NMS puts first); outputs as in :func:`compare_outputs`.
    """
    (r_ref, s_ref), (r_test, s_test) = reference, test
    if r_ref.shape != r_test.shape or not len(r_ref):
        raise ValueError(f"need outputs of the same, non-zero number of images: {r_ref.shape} vs {r_test.shape}")
    a_ref, a_test = s_ref.argmax(axis=1), s_test.argmax(axis=1)
    rows = np.arange(len(s_ref))
    tie = s_ref[rows, a_test] >= s_ref[rows, a_ref] - tie_scores
    same = np.array([bool(correct(r_test[i, a_test[i]], r_ref[i, a_ref[i]]).any()) for i in rows])
    proposed = np.array([bool(correct(r_test[i, a_test[i]], r_ref[i, a_test[i]]).any()) for i in rows])
    return float(np.mean(same | (tie & proposed)))


def _split_refs(data: Path, split: str, val_fraction: float, seed: int, subset: str) -> tuple[object, np.ndarray]:
    from grasp.data import open_dataset, split_indices

    ds = open_dataset(data)
    if subset == "all":
        return ds, np.arange(len(ds))
    if subset != "val":
        raise ValueError(f"subset must be 'val' or 'all', got {subset!r}")
    return ds, split_indices(ds.group_ids, split, val_fraction, seed)[1]


def validation_images(data: Path = CORNELL, limit: int = 0, split: str = "object", val_fraction: float = 0.2,
                      seed: int = 0, subset: str = "val") -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Images (S, S, 3) uint8 and ground-truth rectangles of the validation split (the first ``limit``; 0: all),
    as ``grasp evaluate`` and training split them; ``subset="all"``: every sample of ``data`` (a folder written
    by :func:`export_split`)."""
    ds, idx = _split_refs(data, split, val_fraction, seed, subset)
    if limit:
        idx = idx[:limit]
    samples = [ds[int(i)] for i in idx]
    return [s.image for s in samples], [s.positives for s in samples]


def export_split(data: Path, out: Path, split: str = "object", val_fraction: float = 0.2, seed: int = 0) -> int:
    """Copy the validation split's files (image, grasp labels) into ``out``, e.g. to take them to a GPU host
    without the whole data set; read them back with ``subset="all"``.  Returns the number of samples."""
    ds, idx = _split_refs(data, split, val_fraction, seed, "val")
    out.mkdir(parents=True, exist_ok=True)
    for i in idx:
        ref = ds.refs[int(i)]
        for path in (ref.image, ref.positives, ref.negatives):
            if path is not None:
                shutil.copyfile(path, out / path.name)
    return len(idx)


def _run(predictor: OnnxPredictor, images: Sequence[np.ndarray], batch: int) -> tuple[np.ndarray, np.ndarray, float]:
    """Raw outputs of every image (batched) and the seconds it took, after one warm-up batch."""
    predictor(np.stack(images[:batch]))
    t0 = time.perf_counter()
    outs = [predictor(np.stack(images[i:i + batch])) for i in range(0, len(images), batch)]
    dt = time.perf_counter() - t0
    return np.concatenate([r for r, _ in outs]), np.concatenate([s for _, s in outs]), dt


def parity(model: str | Path, images: Sequence[np.ndarray], gts: Sequence[np.ndarray] | None = None,
           test: Placement = CPU_FP16, reference: Placement = CPU, batch: int = EVAL_BATCH,
           tolerance: Tolerance = FP16_TOLERANCE, threads: int = 0) -> dict:
    """Compare ``test`` with ``reference`` (fp32 on the CPU) on ``images``: raw outputs, top-1 agreement and,
    with ground truth ``gts``, rectangle-metric accuracy of both.  ``passed`` says whether all is within
    ``tolerance``."""
    if not images:
        raise ValueError("no images to compare on")
    ref_p = OnnxPredictor(str(model), threads, reference, batch)
    test_p = OnnxPredictor(str(model), threads, test, batch)
    r_ref, s_ref, t_ref = _run(ref_p, images, batch)
    r_test, s_test, t_test = _run(test_p, images, batch)
    raw = compare_outputs((r_ref, s_ref), (r_test, s_test), tolerance)
    agreement = top1_agreement((r_ref, s_ref), (r_test, s_test), tolerance.scores)
    report = {"model": str(model), "images": len(images), "batch": batch,
              "reference": {**reference.describe(), "images_per_s": round(len(images) / t_ref, 1)},
              "test": {**test.describe(), "images_per_s": round(len(images) / t_test, 1)},
              "tolerance": asdict(tolerance), "outputs": raw, "top1_agreement": agreement}
    within = [*raw["within"].values(), agreement >= tolerance.top1_agreement]
    if gts is not None:
        ranked_ref, ranked_test = _ranked(r_ref, s_ref), _ranked(r_test, s_test)
        acc_ref, acc_test = topk_accuracy(ranked_ref, gts), topk_accuracy(ranked_test, gts)
        delta = (acc_test["top1"] - acc_ref["top1"]) * PERCENT
        report["accuracy"] = {"reference": acc_ref, "test": acc_test, "top1_delta_points": round(delta, 3)}
        within.append(abs(delta) <= tolerance.accuracy_points)
    report["passed"] = all(within)
    return report


def _ranked(rects: np.ndarray, scores: np.ndarray) -> list[np.ndarray]:
    """Per image the ranked rectangles (k, 5), as ``grasp evaluate`` ranks them."""
    return [rank_grasps(r, s, top_k=EVAL_TOP_K).rects for r, s in zip(rects, scores, strict=True)]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m grasp.evaluation.parity", description=__doc__.splitlines()[0])
    p.add_argument("model", type=Path, nargs="?", help="ONNX grasp model (fp32); not needed with --export-split")
    p.add_argument("--provider", choices=sorted(PROVIDERS), default="cpu")
    p.add_argument("--precision", choices=PRECISIONS, default="fp16")
    p.add_argument("--device-id", type=int, default=0)
    p.add_argument("--data", type=Path, default=CORNELL)
    p.add_argument("--subset", choices=["val", "all"], default="val",
                   help="all: every sample of --data (a folder written by --export-split)")
    p.add_argument("--limit", type=int, default=0, help="first N validation images (0: the whole split)")
    p.add_argument("--export-split", type=Path, metavar="DIR",
                   help="only copy the validation split's files into DIR (to take to a GPU host), then exit")
    p.add_argument("--batch", type=int, default=EVAL_BATCH)
    p.add_argument("--trt-cache-dir", type=Path)
    p.add_argument("--out", type=Path, help="also write the JSON report here")
    a = p.parse_args(argv)
    if a.export_split:
        print(f"{export_split(a.data, a.export_split)} validation samples copied to {a.export_split}")
        return 0
    if a.model is None:
        p.error("the model is required (except with --export-split)")
    images, gts = validation_images(a.data, a.limit, subset=a.subset)
    report = parity(a.model, images, gts, Placement(a.provider, a.device_id, a.precision, a.trt_cache_dir),
                    batch=a.batch)
    text = json.dumps(report, indent=2)
    if a.out:
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.write_text(text)
    print(text)
    return 0 if report["passed"] else 1


if __name__ == "__main__":
    sys.exit(main())
