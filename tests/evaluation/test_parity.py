"""grasp.evaluation.parity on real Cornell crops through real onnxruntime sessions: fp16 vs fp32 parity."""

from __future__ import annotations

import numpy as np
import pytest

from grasp.evaluation.metrics import correct
from grasp.evaluation.parity import (
    CPU_FP16,
    FP16_TOLERANCE,
    compare_outputs,
    main,
    parity,
    top1_agreement,
    validation_images,
)
from grasp.onnx_contract import CPU, INPUT_NAME, OUTPUT_NAMES, open_session

N_IMAGES = 24

pytestmark = pytest.mark.requires_cornell



@pytest.fixture(scope="module")
def val(cornell_root) -> tuple[list[np.ndarray], list[np.ndarray]]:
    return validation_images(cornell_root, limit=N_IMAGES)


@pytest.fixture(scope="module")
def fp32_outputs(shipped_multigrasp, val) -> tuple[np.ndarray, np.ndarray]:
    sess = open_session(shipped_multigrasp, CPU)
    x = np.stack(val[0]).transpose(0, 3, 1, 2).astype(np.float32)
    rects, scores = sess.run(list(OUTPUT_NAMES), {INPUT_NAME: x})
    return rects, scores


def test_the_validation_split_is_real_images_with_ground_truth(val):
    images, gts = val
    assert len(images) == len(gts) == N_IMAGES
    assert images[0].shape == (224, 224, 3) and images[0].dtype == np.uint8 and images[0].std() > 10
    assert all(g.ndim == 2 and g.shape[1] == 5 and len(g) for g in gts)


def test_fp32_against_itself_is_exact(shipped_multigrasp, val):
    report = parity(shipped_multigrasp, *val, test=CPU, reference=CPU, batch=8)
    assert report["passed"] and report["top1_agreement"] == 1.0
    assert report["outputs"]["max_score_diff"] == 0.0 and report["outputs"]["max_rect_px_diff"] == 0.0
    assert report["accuracy"]["top1_delta_points"] == 0.0


def test_fp16_on_the_cpu_is_within_the_stated_tolerance(shipped_multigrasp, val):
    report = parity(shipped_multigrasp, *val, test=CPU_FP16, batch=8)
    assert report["test"]["precision"] == "fp16" and report["reference"]["precision"] == "fp32"
    out = report["outputs"]
    assert 0 < out["max_score_diff"] <= FP16_TOLERANCE.scores  # really a different graph, and close
    assert out["anchors_compared"] > 0 and all(out["within"].values())
    acc = report["accuracy"]
    assert abs(acc["top1_delta_points"]) <= FP16_TOLERANCE.accuracy_points and 0 < acc["reference"]["top1"] <= 1
    assert report["passed"]


def test_outputs_outside_the_tolerance_are_caught(fp32_outputs):
    rects, scores = fp32_outputs
    same = compare_outputs((rects, scores), (rects.copy(), scores.copy()))
    assert all(same["within"].values()) and same["max_score_diff"] == 0.0
    shifted = rects.copy()
    shifted[..., 0] += 3 * FP16_TOLERANCE.rect_px
    off = compare_outputs((rects, scores), (shifted, scores + 2 * FP16_TOLERANCE.scores))
    assert off["within"] == {"scores": False, "rect_px": False, "theta_rad": True}
    assert off["max_rect_px_diff"] == pytest.approx(3 * FP16_TOLERANCE.rect_px, abs=1e-3)
    turned = rects.copy()
    turned[..., 4] += np.pi  # the same grasp: angles are modulo pi
    assert compare_outputs((rects, scores), (turned, scores))["within"]["theta_rad"]
    turned[..., 4] += 0.2
    assert not compare_outputs((rects, scores), (turned, scores))["within"]["theta_rad"]
    with pytest.raises(ValueError, match="shape"):
        compare_outputs((rects, scores), (rects[:1], scores[:1]))


def test_top1_agreement_uses_the_rectangle_metric_and_forgives_near_ties(fp32_outputs):
    rects, scores = fp32_outputs
    assert top1_agreement((rects, scores), (rects, scores)) == 1.0
    moved = rects.copy()
    moved[..., 0] += 60.0  # far beyond IoU 0.25
    assert top1_agreement((rects, scores), (moved, scores)) == 0.0
    half = rects.copy()
    half[: len(rects) // 2, :, 0] += 60.0
    assert top1_agreement((rects, scores), (half, scores)) == pytest.approx(0.5, abs=1 / len(rects))
    # the test run picks the runner-up anchor: agreement only where fp32 itself nearly tied the two
    order = np.argsort(-scores, axis=1)
    rows = np.arange(len(scores))
    swapped = scores.copy()
    swapped[rows, order[:, 1]] = scores[rows, order[:, 0]] + 1e-3
    gap = scores[rows, order[:, 0]] - scores[rows, order[:, 1]]
    same_place = np.array([bool(correct(rects[i, order[i, 1]], rects[i, order[i, 0]]).any()) for i in rows])
    want = np.mean((gap <= FP16_TOLERANCE.scores) | same_place)
    assert top1_agreement((rects, scores), (rects, swapped)) == pytest.approx(want)
    assert top1_agreement((rects, scores), (rects, swapped), tie_scores=1.0) == 1.0


def test_the_command_line_writes_the_report_and_exits_by_the_verdict(shipped_multigrasp, cornell_root, tmp_path,
                                                                       capsys):
    out = tmp_path / "parity.json"
    rc = main([str(shipped_multigrasp), "--data", str(cornell_root), "--limit", "8", "--batch", "4", "--out", str(out)])
    assert rc == 0 and '"passed": true' in out.read_text() and "top1_agreement" in capsys.readouterr().out


def test_the_exported_split_reads_back_as_the_same_validation_images(cornell_root, tmp_path, val):
    out = tmp_path / "val"
    n = main(["--data", str(cornell_root), "--export-split", str(out)])
    assert n == 0 and len(list(out.glob("pcd*r.jpg"))) > N_IMAGES
    images, gts = validation_images(out, limit=N_IMAGES, subset="all")
    want_images, want_gts = val
    assert len(images) == N_IMAGES
    for a, b, g, h in zip(images, want_images, gts, want_gts, strict=True):
        np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(g, h)
