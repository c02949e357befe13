"""Checkpoint -> ONNX: checker, metadata, dynamic batch, and onnxruntime-vs-torch parity on real images."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
import pytest

from export import export_onnx
from export.onnx_export import PARITY_ATOL, ExportError, check_contract
from grasp import manifest
from grasp.data import CornellDataset
from grasp.models import build_model, save_checkpoint
from grasp.models.symmetry import SYMMETRIES
from grasp.onnx_contract import METADATA_KEYS, SYMMETRIES_KEY

CORNELL = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "cornell-crops"


def _images(n: int = 4) -> np.ndarray:
    if CORNELL.is_dir():
        ds = CornellDataset(CORNELL)
        return np.stack([ds[i * 97].image for i in range(n)])
    return np.random.default_rng(0).integers(0, 256, (n, 224, 224, 3), dtype=np.uint8)


@pytest.mark.parametrize("arch,cfg", [("multigrasp", {"anchors": [[30.0, 15.0, 0.0], [30.0, 15.0, 1.2]]}),
                                      ("singlegrasp", {"width_mult": 0.125})])
def test_export_checks_parity_and_writes_the_contract(tmp_path, arch, cfg):
    model = build_model(arch, cfg)
    save_checkpoint(tmp_path / "m.pt", model, metrics={"top1": 0.5, "top5": 0.7})
    report = export_onnx(tmp_path / "m.pt", tmp_path / "m.onnx", version="7", check_images=_images())
    assert report.max_abs_diff["rects"] < PARITY_ATOL and report.max_abs_diff["scores"] < PARITY_ATOL
    proto = onnx.load(str(tmp_path / "m.onnx"))
    assert proto.opset_import[0].version >= 17
    meta = {p.key: p.value for p in proto.metadata_props}
    assert sorted(meta) == sorted(METADATA_KEYS)  # the contract module names every key the export writes
    assert meta["model_name"] == arch and meta["model_version"] == "7" and meta["input_size"] == "224"
    assert json.loads(meta["val_accuracy"]) == {"top1": 0.5, "top5": 0.7}
    assert json.loads(meta["anchors"]) == cfg.get("anchors", [])
    sess = ort.InferenceSession(str(tmp_path / "m.onnx"), providers=["CPUExecutionProvider"])
    assert [i.name for i in sess.get_inputs()] == ["image"]
    rects, scores = sess.run(["rects", "scores"], {"image": np.zeros((3, 3, 224, 224), np.float32)})
    k = 2 * 14 * 14 if arch == "multigrasp" else 1
    assert rects.shape == (3, k, 5) and scores.shape == (3, k)


def test_export_fails_and_leaves_no_file_when_parity_is_not_met(tmp_path, capsys):
    from grasp_cli.main import main

    save_checkpoint(tmp_path / "m.pt", build_model("multigrasp", {"anchors": [[30.0, 15.0, 0.0]]}))
    with pytest.raises(ExportError, match="disagree on 4 images"):
        export_onnx(tmp_path / "m.pt", tmp_path / "m.onnx", check_images=_images(), atol=1e-9)
    assert not (tmp_path / "m.onnx").exists()
    # the command line says so and exits non-zero
    assert main(["export", str(tmp_path / "m.pt"), "--out", str(tmp_path / "m.onnx"), "--atol", "1e-9"]) == 1
    assert "disagree" in capsys.readouterr().err and not (tmp_path / "m.onnx").exists()


def test_contract_check_reads_the_file_as_the_service_does(tmp_path):
    save_checkpoint(tmp_path / "m.pt", build_model("singlegrasp", {"width_mult": 0.125}))
    export_onnx(tmp_path / "m.pt", tmp_path / "m.onnx", check_images=_images(2))
    check_contract(tmp_path / "m.onnx", 224)
    proto = onnx.load(str(tmp_path / "m.onnx"))
    del proto.metadata_props[:]  # a file written by another tool, without the metadata
    onnx.save(proto, str(tmp_path / "bare.onnx"))
    with pytest.raises(ExportError, match="metadata lacks"):
        check_contract(tmp_path / "bare.onnx", 224)


@pytest.mark.parametrize("arch,cfg", [("multigrasp", {"trunk": "lite0", "head_width": 32,
                                                     "anchors": [[40.0, 20.0, 0.0]]}),
                                      ("singlegrasp", {"backbone": "lite0", "lite_reduce": 16, "hidden": 32})])
def test_lite0_networks_export_within_tolerance(tmp_path, arch, cfg):
    model = build_model(arch, cfg)
    save_checkpoint(tmp_path / "m.pt", model)
    report = export_onnx(tmp_path / "m.pt", tmp_path / "m.onnx", check_images=_images())
    assert report.max_abs_diff["rects"] < PARITY_ATOL
    meta = onnx.load(str(tmp_path / "m.onnx")).metadata_props
    assert json.loads({p.key: p.value for p in meta}["mean"]) == [127.0, 127.0, 127.0]


def test_the_exported_hypotheses_net_serves_the_most_confident_rectangle(tmp_path):
    import torch

    torch.manual_seed(1)
    model = build_model("singlegrasp", {"width_mult": 0.125, "hypotheses": 4})
    for p in model.box_branch.parameters():  # confidences far apart, so the choice differs between images
        p.data.normal_(0, 0.5)
    save_checkpoint(tmp_path / "m.pt", model)
    images = _images(6)
    report = export_onnx(tmp_path / "m.pt", tmp_path / "m.onnx", check_images=images)
    assert max(report.max_abs_diff.values()) < PARITY_ATOL
    sess = ort.InferenceSession(str(tmp_path / "m.onnx"), providers=["CPUExecutionProvider"])
    x = np.ascontiguousarray(images.transpose(0, 3, 1, 2), dtype=np.float32)
    rects, scores = sess.run(["rects", "scores"], {"image": x})
    with torch.no_grad():
        hyp, logits = model.eval()(torch.from_numpy(x))
    best = logits.argmax(1).numpy()
    assert rects.shape == (6, 1, 5) and len(set(best.tolist())) > 1
    assert np.allclose(rects[:, 0], hyp.numpy()[np.arange(6), best], atol=PARITY_ATOL)
    assert np.allclose(scores[:, 0], 1 / (1 + np.exp(-logits.numpy().max(1))), atol=1e-5)


def test_symmetry_averaged_export_matches_torch_and_is_mirror_blind(tmp_path):
    anchors = [[30.0, 15.0, float(np.radians(a))] for a in (-75, -45, -15, 15, 45, 75)]
    model = build_model("multigrasp", {"anchors": anchors})
    for p in model.parameters():  # far from the init, where the plain net sees a mirror image differently
        p.data.normal_(0, 0.1)
    save_checkpoint(tmp_path / "m.pt", model)
    report = export_onnx(tmp_path / "m.pt", tmp_path / "avg.onnx", check_images=_images(), symmetries=SYMMETRIES)
    assert max(report.max_abs_diff.values()) < PARITY_ATOL
    assert json.loads(report.metadata[SYMMETRIES_KEY]) == list(SYMMETRIES)
    assert report.metadata["model_name"] == "multigrasp-avg"
    assert json.loads(export_onnx(tmp_path / "m.pt", tmp_path / "plain.onnx").metadata[SYMMETRIES_KEY]) == [""]
    x = np.ascontiguousarray(_images(1).transpose(0, 3, 1, 2), dtype=np.float32)
    for name, blind in (("avg.onnx", True), ("plain.onnx", False)):
        sess = ort.InferenceSession(str(tmp_path / name), providers=["CPUExecutionProvider"])
        (s,), (s_mirror,) = (sess.run(["scores"], {"image": v})[0] for v in (x, x[..., ::-1].copy()))
        assert np.allclose(np.sort(s), np.sort(s_mirror), atol=1e-5) == blind
    save_checkpoint(tmp_path / "s.pt", build_model("singlegrasp", {"width_mult": 0.125}))
    with pytest.raises(ValueError, match="multi-grasp"):
        export_onnx(tmp_path / "s.pt", tmp_path / "s.onnx", symmetries=("", "h"))


def test_an_export_into_the_model_store_is_refused_before_any_work(tmp_path):
    from export.objdet import stamp

    store_file = manifest.SHIPPED_MODELS_DIR / "multigrasp-v99.onnx"
    with pytest.raises(manifest.ManifestError, match="is in the model store .*ship"):
        export_onnx(tmp_path / "no-such.pt", store_file)  # refused before the checkpoint is read
    with pytest.raises(manifest.ManifestError, match="ship"):
        stamp(manifest.load().path("objdet"), manifest.load().path("objdet"), "7", 0.5)
    assert not store_file.exists()
