"""sim.calibrate: ranks 1..R of a real (tiny) ONNX model executed per scene, summarised and drawn."""

from __future__ import annotations

import json

import numpy as np
import pytest

from grasp.evaluation.calibration import expected_calibration_error
from sim.calibrate import DIAGRAM, TRIALS
from sim.cli import main

RANKS, SINGLE, CLUTTER = 2, 2, 1


def test_calibrate_executes_each_rank_and_reports(tiny_model, tmp_path, capsys):
    argv = ["calibrate", "--model", str(tiny_model), "--single", str(SINGLE), "--clutter", str(CLUTTER),
            "--min-objects", "3", "--max-objects", "3", "--ranks", str(RANKS), "--seed", "7",
            "--out", str(tmp_path), "--quiet"]
    assert main(argv) == 0
    printed = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    record = json.loads((tmp_path / TRIALS).read_text())
    trials = record["trials"]
    per_scene = {}
    for t in trials:
        per_scene.setdefault((t["setting"], t["scene"]), []).append(t["rank"])
        assert t["lifted"] == (t["reason"] == "success")
    assert set(per_scene) <= {("single", i) for i in range(SINGLE)} | {("clutter", i) for i in range(CLUTTER)}
    assert all(r == list(range(1, len(r) + 1)) and len(r) <= RANKS for r in per_scene.values())
    scores = np.array([t["score"] for t in trials])
    lifted = np.array([t["lifted"] for t in trials])
    assert printed["trials"] == len(trials) == record["summary"]["trials"]
    assert printed["ece"] == pytest.approx(expected_calibration_error(scores, lifted))
    assert record["config"]["seed"] == 7 and record["ranks"] == RANKS
    assert (tmp_path / DIAGRAM).read_bytes()[:4] == b"\x89PNG"


def test_calibrate_rejects_bad_arguments(tiny_model, tmp_path, capsys):
    with pytest.raises(SystemExit):
        main(["calibrate", "--model", str(tiny_model), "--ranks", "0", "--out", str(tmp_path)])
    assert main(["calibrate", "--model", str(tmp_path / "none.onnx"), "--out", str(tmp_path)]) == 2
    assert "not found" in capsys.readouterr().err
