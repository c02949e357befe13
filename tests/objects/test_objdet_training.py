"""The detector: a short seeded training run on a tiny tool-scene dataset through the shared loop, checkpoint,
ONNX export (``grasp export``'s exporter) with parity."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import onnx
import pytest
import torch

from export import export_onnx
from export.objdet import stamp
from export.onnx_export import PARITY_ATOL
from grasp.models import build_model, load_checkpoint, save_checkpoint
from grasp.models.objdet import ObjDet, ObjDetConfig, SymmetryAveraged
from grasp.models.symmetry import SYMMETRIES
from grasp.objdet_post import DEFAULT_CONF, LAYOUT_GRASP, OnnxObjectDetector
from grasp.training.objdet import augment, build_objdet_targets, initial_model
from grasp.training.train import TrainConfig, train
from sim.tool_scenes import ToolSceneConfig, write_dataset
from sim.tools import TOOL_CLASSES

SIZE = 256


def _cfg(data, out, **kw) -> TrainConfig:
    """The detector's defaults, tiny: one batch of two scenes per step."""
    roots = [str(d) for d in data] if isinstance(data, list) else [str(data)]
    return replace(TrainConfig.defaults("objdet"), **{"data": roots, "out": str(out), "epochs": 1, "batch_size": 2,
                                                      **kw})


def _rows(out) -> list[dict]:
    return [json.loads(line) for line in (out / "log.jsonl").read_text().splitlines()]


def test_training_run_checkpoint_and_export(tool_scenes, tmp_path):
    out = tmp_path / "run"
    summary = train(_cfg(tool_scenes, out, epochs=2), progress=False)
    assert summary["train_scenes"] == 4 and summary["heldout_scenes"] == 2
    assert summary["epochs"] == 2 and 0.0 <= summary["best_map50"] <= 1.0
    model, ckpt = load_checkpoint(out / "best.pt")
    assert model.config.classes == TOOL_CLASSES and model.config.input_size == SIZE and ckpt["arch"] == "objdet"
    rows = _rows(out)
    assert [r["epoch"] for r in rows] == [1, 2] and rows[-1]["step"] == 4
    assert set(rows[-1]["val_ap50"]) == set(TOOL_CLASSES) and rows[-1]["loss_total"] > 0
    report = export_onnx(out / "best.pt", tmp_path / "objdet.onnx")
    assert set(report.max_abs_diff) == {"boxes", "scores"} and max(report.max_abs_diff.values()) < PARITY_ATOL
    meta = {p.key: p.value for p in onnx.load(str(tmp_path / "objdet.onnx")).metadata_props}
    assert json.loads(meta["classes"]) == list(TOOL_CLASSES) and meta["model_name"] == "objdet"
    assert meta["object_scale"] == "0.7" and float(meta["conf_threshold"]) == DEFAULT_CONF
    det = OnnxObjectDetector(tmp_path / "objdet.onnx")
    assert det.info.layout == LAYOUT_GRASP and det.classes == TOOL_CLASSES
    assert det.info.object_scale == pytest.approx(0.7)  # the tool scenes' 1.66 mm per pixel
    res = det.detect(np.zeros((200, 300, 3), np.uint8), conf=0.0, max_det=5)
    assert len(res) == 5 and res.boxes.shape == (5, 4)


def test_seeded_training_is_reproducible(tool_scenes, tmp_path):
    train(_cfg(tool_scenes, tmp_path / "a"), progress=False)
    train(_cfg(tool_scenes, tmp_path / "b"), progress=False)
    assert _rows(tmp_path / "a")[0]["loss_obj"] == _rows(tmp_path / "b")[0]["loss_obj"] > 0


def test_model_output_layout():
    model = ObjDet(ObjDetConfig(classes=("a", "b", "c"), input_size=128)).eval()
    with torch.no_grad():
        boxes, scores = model.predict(torch.zeros(2, 3, 128, 128))
    assert boxes.shape == (2, 16 * 16, 4) and scores.shape == (2, 256, 3)
    assert torch.all(boxes[..., 2] > boxes[..., 0]) and torch.all((scores >= 0) & (scores <= 1))


def _mirrored(boxes: torch.Tensor, scores: torch.Tensor, grid: int, size: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Outputs (N, K, 4), (N, K, C) of an image -> what they are for the image mirrored left-right."""
    n = boxes.shape[0]
    b = boxes.reshape(n, grid, grid, 4).flip(2).reshape(n, -1, 4)
    b = torch.stack([size - b[..., 2], b[..., 1], size - b[..., 0], b[..., 3]], dim=-1)
    return b, scores.reshape(n, grid, grid, -1).flip(2).reshape(n, grid * grid, -1)


def test_symmetry_averaging_is_equivariant():
    torch.manual_seed(0)
    model = ObjDet(ObjDetConfig(classes=("a", "b"), input_size=64)).eval()
    for p in model.parameters():  # weights far from the init, so the plain net is not symmetric
        p.data.normal_(0, 0.3)
    image = torch.rand(2, 3, 64, 64) * 255
    with torch.no_grad():
        plain = model.predict(image), model.predict(image.flip(-1))
        avg = SymmetryAveraged(model)
        both = avg.predict(image), avg.predict(image.flip(-1))
        transposed = avg.predict(image.transpose(-1, -2))
        alone = SymmetryAveraged(model, ("",)).predict(image)
    want = _mirrored(*both[0], 8, 64)
    torch.testing.assert_close(both[1][0], want[0], atol=1e-3, rtol=0)
    torch.testing.assert_close(both[1][1], want[1], atol=1e-5, rtol=0)
    # the plain net disagrees with itself under the mirror; the average over all eight symmetries does not
    assert (plain[1][1] - _mirrored(*plain[0], 8, 64)[1]).abs().max() > 1e-2
    t_scores = transposed[1].reshape(2, 8, 8, -1).transpose(1, 2).reshape(2, 64, -1)
    torch.testing.assert_close(t_scores, both[0][1], atol=1e-5, rtol=0)
    torch.testing.assert_close(alone[1], model.predict(image)[1])
    assert len(SYMMETRIES) == 8 and len(set(SYMMETRIES)) == 8
    for bad in ((), ("x",)):
        with pytest.raises(ValueError, match="symmetries"):
            SymmetryAveraged(model, bad)


def test_symmetry_averaged_export_matches_torch(tool_scenes, tmp_path):
    train(_cfg(tool_scenes, tmp_path / "r"), progress=False)
    report = export_onnx(tmp_path / "r" / "best.pt", tmp_path / "avg.onnx", symmetries=SYMMETRIES)
    assert max(report.max_abs_diff.values()) < PARITY_ATOL
    assert json.loads(report.metadata["symmetries"]) == list(SYMMETRIES)
    plain = export_onnx(tmp_path / "r" / "best.pt", tmp_path / "plain.onnx")
    assert json.loads(plain.metadata["symmetries"]) == [""]
    det, ref = OnnxObjectDetector(tmp_path / "avg.onnx"), OnnxObjectDetector(tmp_path / "plain.onnx")
    frame = np.random.default_rng(3).integers(0, 256, (120, 160, 3), dtype=np.uint8)
    a, b = det.detect(frame, conf=0.0, max_det=3), det.detect(frame[:, ::-1].copy(), conf=0.0, max_det=3)
    np.testing.assert_allclose(np.sort(a.scores), np.sort(b.scores), atol=1e-5)  # mirror-blind
    assert len(ref.detect(frame, conf=0.0, max_det=3)) == 3


def test_targets_mark_the_centre_cell():
    heat, weight, cls, tbox = build_objdet_targets(np.array([[40.0, 40.0, 104.0, 72.0]]), np.array([2]), 32, 8)
    centre = (56 // 8) * 32 + (72 // 8)
    assert heat[centre] == 1.0 and weight[centre] == 1.0 and cls[centre] == 2
    np.testing.assert_allclose(tbox[centre], [40, 40, 104, 72])
    assert weight.sum() > 1 and heat.max() == 1.0 and (weight > 0).sum() < 20


def test_augment_keeps_boxes_on_the_object():
    img = np.zeros((64, 64, 3), np.uint8)
    img[10:20, 30:50] = 255
    box = np.array([[30.0, 10.0, 50.0, 20.0]])
    rng = np.random.default_rng(1)
    for _ in range(8):
        out, b = augment(img, box, rng)
        x0, y0, x1, y1 = b[0].astype(int)
        assert out[y0:y1, x0:x1].mean() > 200 and out.dtype == np.float32


def test_stamp_rewrites_version_and_threshold_only(tmp_path):
    from tests.objects.conftest import build_grasp_layout_model

    src = build_grasp_layout_model(tmp_path / "a.onnx", np.array([[0, 0, 8, 8]], float), np.array([[0.5]]), ["x"], 32)
    meta = stamp(src, tmp_path / "b.onnx", "2", 0.37)
    assert meta["model_version"] == "2" and meta["conf_threshold"] == "0.37" and meta["object_scale"] == "0.7"
    det = OnnxObjectDetector(tmp_path / "b.onnx")
    assert det.info.conf == pytest.approx(0.37) and det.classes == ("x",)
    a, b = onnx.load(str(src)), onnx.load(str(tmp_path / "b.onnx"))
    assert a.graph == b.graph  # same weights
    with pytest.raises(ValueError, match="conf_threshold"):
        stamp(src, tmp_path / "c.onnx", "3", 1.2)


def test_stamp_writes_per_class_thresholds(tmp_path):
    from tests.objects.conftest import build_grasp_layout_model

    src = build_grasp_layout_model(
        tmp_path / "a.onnx", np.array([[0, 0, 8, 8]], float), np.array([[0.5, 0.1]]), ["x", "y"], 32
    )
    meta = stamp(src, tmp_path / "b.onnx", "3", 0.63, class_thresholds={"x": 0.44})
    assert json.loads(meta["conf_thresholds"]) == {"x": 0.44} and meta["conf_threshold"] == "0.63"
    det = OnnxObjectDetector(tmp_path / "b.onnx")
    assert det.info.conf_of("x") == 0.44 and det.info.conf_of("y") == 0.63
    assert onnx.load(str(src)).graph == onnx.load(str(tmp_path / "b.onnx")).graph  # same weights
    again = stamp(tmp_path / "b.onnx", tmp_path / "c.onnx", "4", 0.5)  # restamped without: none left
    assert "conf_thresholds" not in again and again["nms"] == "class"
    agnostic = stamp(tmp_path / "b.onnx", tmp_path / "e.onnx", "5", 0.5, nms_mode="agnostic")
    assert OnnxObjectDetector(tmp_path / "e.onnx").info.nms == "agnostic" and agnostic["nms"] == "agnostic"
    with pytest.raises(ValueError, match="nms"):
        stamp(src, tmp_path / "f.onnx", "3", 0.5, nms_mode="sometimes")
    for bad in ({"z": 0.4}, {"x": 2.0}):
        with pytest.raises(ValueError, match="conf_thresholds"):
            stamp(src, tmp_path / "d.onnx", "3", 0.63, class_thresholds=bad)


def test_training_reads_several_datasets(tool_scenes, tmp_path_factory, tmp_path):
    other = tmp_path_factory.mktemp("toolscenes-b")
    cfg = ToolSceneConfig(tools=(1, 1), distractors=(0, 0))
    write_dataset(other, "train", 2, cfg, start=10, progress=False)
    write_dataset(other, "heldout", 1, cfg, start=10, progress=False)
    summary = train(_cfg([tool_scenes, other], tmp_path), progress=False)
    assert summary["train_scenes"] == 6 and summary["heldout_scenes"] == 3
    rec = _rows(tmp_path)[0]
    assert set(rec["val_map50_by_data"]) == {str(tool_scenes), str(other)}
    assert rec["val_map50"] == pytest.approx(np.mean(list(rec["val_map50_by_data"].values())))
    repeated = train(_cfg([tool_scenes, other], tmp_path / "rep", data_repeat=[1, 2]), progress=False)
    assert repeated["train_scenes"] == 8 and repeated["heldout_scenes"] == 3


def test_fine_tuning_starts_from_the_checkpoint(tool_scenes, tmp_path):
    first = tmp_path / "first"
    train(_cfg(tool_scenes, first), progress=False)
    start, _ = load_checkpoint(first / "last.pt")
    tuning = _cfg(tool_scenes, tmp_path / "tuned", init=str(first / "last.pt"))
    model = initial_model(tuning, TOOL_CLASSES, SIZE)
    for name, value in start.state_dict().items():
        assert torch.equal(model.state_dict()[name], value), name
    assert model.training
    fresh = initial_model(_cfg(tool_scenes, tmp_path), TOOL_CLASSES, SIZE)
    assert not torch.equal(fresh.state_dict()["cls.1.weight"], start.state_dict()["cls.1.weight"])
    with pytest.raises(ValueError, match="differ from the data"):
        initial_model(tuning, TOOL_CLASSES[:2], SIZE)
    save_checkpoint(tmp_path / "grasp.pt", build_model("singlegrasp", {"width_mult": 0.125}))
    with pytest.raises(ValueError, match="not objdet"):  # a grasp net's checkpoint is no detector to tune
        initial_model(replace(tuning, init=str(tmp_path / "grasp.pt")), TOOL_CLASSES, SIZE)
    # a fine-tuning run with no learning rate keeps the weights and records where it started
    train(replace(tuning, lr=0.0), progress=False)
    tuned, ckpt = load_checkpoint(tmp_path / "tuned" / "last.pt")
    assert ckpt["train_config"]["init"] == str(first / "last.pt")
    assert torch.allclose(tuned.state_dict()["cls.1.weight"], start.state_dict()["cls.1.weight"])


def test_the_old_entry_point_names_the_command_that_replaced_it():
    from grasp.training.objdet import main

    with pytest.raises(SystemExit, match="grasp train --model objdet"):
        main(["--data", "runs/objdet/data"])
