"""The ``grasp`` command line, run as a user runs it (a subprocess, from another directory)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from grasp import manifest
from grasp.geometry import from_corners

REPO = Path(__file__).resolve().parents[2]
SHIPPED = manifest.load()
CORNELL = REPO.parent / "shared" / "data" / "cornell-crops"


def grasp(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "grasp_cli.main", *args], capture_output=True, text=True,
                          cwd=cwd, timeout=300)


@pytest.mark.parametrize("model", ["multi", "single"])
def test_predict_prints_one_ranked_json_line_per_image(tmp_path, model):
    import cv2

    frame = np.random.default_rng(1).integers(0, 256, (480, 640, 3), dtype=np.uint8)
    cv2.imwrite(str(tmp_path / "a.png"), frame)
    cv2.imwrite(str(tmp_path / "b.jpg"), frame[:300, :200])
    proc = grasp("predict", "--model", str(SHIPPED.path(model)), "--top-k", "3", "a.png", "b.jpg", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    lines = [json.loads(x) for x in proc.stdout.splitlines()]
    assert [(x["image"], x["width"], x["height"]) for x in lines] == [("a.png", 640, 480), ("b.jpg", 200, 300)]
    for line in lines:
        g = line["grasps"]
        assert 1 <= len(g) <= 3
        assert [x["score"] for x in g] == sorted((x["score"] for x in g), reverse=True)
        rect = from_corners(np.array([g[0]["corners"]]))[0]
        assert np.allclose(rect[:4], [*g[0]["center"], g[0]["width"], g[0]["height"]], atol=1e-3)


def test_predict_reports_unreadable_images_and_carries_on(tmp_path):
    (tmp_path / "bad.png").write_bytes(b"not an image")
    proc = grasp("predict", "--model", str(SHIPPED.path("multi")), "bad.png", cwd=tmp_path)
    assert proc.returncode == 1 and "cannot read image bad.png" in proc.stderr


def test_missing_model_is_a_clear_error(tmp_path):
    proc = grasp("predict", "--model", "nope.onnx", "x.png", cwd=tmp_path)
    assert proc.returncode == 2 and "nope.onnx does not exist" in proc.stderr


@pytest.mark.skipif(not CORNELL.is_dir(), reason=f"Cornell crops not found at {CORNELL}")
def test_evaluate_writes_accuracy_and_predictions(tmp_path):
    proc = grasp("evaluate", "--model", str(SHIPPED.path("multi")), "--data", str(CORNELL),
                 "--subset", "val", "--val-fraction", "0.02", "--predictions", "p.json", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout.splitlines()[-1])
    preds = json.loads((tmp_path / "p.json").read_text())
    n = summary["images"]
    assert n == len(preds["predictions"]) > 0
    top1 = sum(p["top1_correct"] for p in preds["predictions"]) / n
    assert summary["top1"] == pytest.approx(top1) and summary["top5"] >= summary["top1"]
