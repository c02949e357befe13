"""The detector through the one exporter (``grasp export``): the shipped checkpoint re-exports to the shipped graph,
the contract check reads a detector file, and ``python -m export.objdet`` only stamps."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import onnx
import pytest

from export.objdet import DETECTOR, main, scene_frames
from export.onnx_export import PARITY_ATOL, ExportError, check_contract
from grasp.objdet_post import CLASS_CONF_KEY, CONF_KEY, NMS_KEY, OBJDET_OUTPUT_NAMES
from grasp.onnx_contract import INPUT_NAME, open_session
from grasp_cli.main import main as grasp

REPO = Path(__file__).resolve().parents[2]
SHIPPED, CHECKPOINT = REPO / "models" / "objdet-v6.onnx", REPO / "models" / "checkpoints" / "objdet-v6.pt"
FRAMES = 2  # the held-out scenes of the tool_scenes fixture
# what differs: stamped after the export (version, thresholds, NMS), and the checkpoint's file name of the time
STAMPED = {"model_version", CONF_KEY, CLASS_CONF_KEY, NMS_KEY, "checkpoint"}


@pytest.fixture
def frames(tool_scenes) -> Path:
    return tool_scenes / "heldout"


def _meta(proto: onnx.ModelProto) -> dict[str, str]:
    return {p.key: p.value for p in proto.metadata_props}


def test_grasp_export_of_the_shipped_checkpoint_reproduces_the_shipped_model(frames, tmp_path, capsys):
    out = tmp_path / "objdet.onnx"
    assert grasp(["export", str(CHECKPOINT), "--out", str(out), "--version", "6-raw", "--symmetries", "all",
                  "--data", str(frames)]) == 0
    report = json.loads(capsys.readouterr().out)
    assert set(report["max_abs_diff"]) == set(OBJDET_OUTPUT_NAMES) and report["images_checked"] == FRAMES
    assert max(report["max_abs_diff"].values()) <= PARITY_ATOL
    ours, shipped = onnx.load(str(out)), onnx.load(str(SHIPPED))
    assert ours.graph == shipped.graph  # the same weights and operators: only the stamp differs
    kept = {k: v for k, v in _meta(shipped).items() if k not in STAMPED}
    assert {k: v for k, v in _meta(ours).items() if k not in STAMPED} == kept
    x = np.ascontiguousarray(scene_frames(frames, FRAMES).transpose(0, 3, 1, 2), dtype=np.float32)
    for got, want in zip(*(open_session(p).run(list(OBJDET_OUTPUT_NAMES), {INPUT_NAME: x}) for p in (out, SHIPPED)),
                         strict=True):
        assert got.shape == want.shape and np.abs(got - want).max() <= PARITY_ATOL


def test_the_contract_check_reads_a_detector_file(tmp_path):
    check_contract(SHIPPED, 256, DETECTOR)
    with pytest.raises(ExportError, match="rects"):  # a detector is not a grasp net
        check_contract(SHIPPED, 256)
    proto = onnx.load(str(SHIPPED))
    del proto.metadata_props[:]
    onnx.save(proto, str(tmp_path / "bare.onnx"))
    with pytest.raises(ExportError, match="metadata lacks"):
        check_contract(tmp_path / "bare.onnx", 256, DETECTOR)


def test_the_module_stamps_and_names_the_export_command(tmp_path):
    with pytest.raises(SystemExit, match="grasp export"):
        main([str(CHECKPOINT), str(tmp_path / "x.onnx")])
    assert not (tmp_path / "x.onnx").exists()
    main(["--stamp", str(SHIPPED), str(tmp_path / "s.onnx"), "--version", "7", "--conf-threshold", "0.5"])
    meta = _meta(onnx.load(str(tmp_path / "s.onnx")))
    assert meta["model_version"] == "7" and meta[CONF_KEY] == "0.5" and CLASS_CONF_KEY not in meta
