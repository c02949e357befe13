"""loadtest.onnx_profile on a real onnxruntime session of the stand-in grasp net."""

from __future__ import annotations

import json

import pytest

from loadtest import onnx_profile


def test_module_of_cuts_node_names_to_their_module():
    assert onnx_profile.module_of("/model/trunk/trunk.1/_blocks.3/conv/Conv_kernel_time") == \
        "model/trunk/trunk.1/_blocks.3"
    assert onnx_profile.module_of("ReorderOutput_token_95_kernel_time").startswith("(outside modules)")


def test_the_profile_shares_the_kernel_time_and_writes_its_report(shipped_multigrasp, tmp_path, capsys):
    model = shipped_multigrasp
    out = tmp_path / "profile.json"
    assert onnx_profile.main([str(model), "--runs", "3", "--out", str(out)]) == 0
    report = json.loads(out.read_text())
    assert report["ms_per_image"] > 0 and report["images_per_s"] > 0
    assert sum(report["module_share"].values()) == pytest.approx(1.0, abs=0.01)
    assert sum(report["op_share"].values()) == pytest.approx(1.0, abs=0.01)
    assert "Conv" in report["op_share"]  # a grasp net is mostly convolutions
    assert "img/s" in capsys.readouterr().out


def test_a_missing_model_is_exit_2(tmp_path, capsys):
    assert onnx_profile.main([str(tmp_path / "none.onnx")]) == 2
    assert "no model" in capsys.readouterr().err
