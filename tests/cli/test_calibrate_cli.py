"""``grasp calibrate``: a Platt fit on trials goes into the checkpoint and through export into the ONNX scores."""

from __future__ import annotations

import json

import numpy as np
import onnxruntime as ort
import pytest

from export import export_onnx
from grasp.evaluation.calibration import fit_platt
from grasp.models import build_model, load_checkpoint, save_checkpoint
from grasp_cli.main import main

ANCHORS = {"anchors": [[30.0, 15.0, 0.0], [30.0, 15.0, 1.2]]}


def _trials(path, scale: float, shift: float, n: int = 400) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(3)
    z = rng.normal(2.0, 1.5, n)
    scores = 1 / (1 + np.exp(-z))
    lifted = rng.random(n) < 1 / (1 + np.exp(-(scale * z + shift)))
    trials = [{"score": float(s), "lifted": bool(y), "rank": 1} for s, y in zip(scores, lifted, strict=True)]
    path.write_text(json.dumps({"config": {"seed": 5}, "trials": trials}))
    return scores, lifted


def test_calibrated_checkpoint_exports_calibrated_scores(tmp_path, capsys):
    save_checkpoint(tmp_path / "m.pt", build_model("multigrasp", ANCHORS), history=[{"epoch": 1}])
    scores, lifted = _trials(tmp_path / "trials.json", 0.5, -1.0)
    argv = ["calibrate", "--checkpoint", str(tmp_path / "m.pt"), "--trials", str(tmp_path / "trials.json"),
            "--out", str(tmp_path / "cal.pt")]
    assert main(argv) == 0
    printed = json.loads(capsys.readouterr().out)
    fit = fit_platt(scores, lifted)
    assert printed["score_scale"] == pytest.approx(fit.scale) and printed["score_shift"] == pytest.approx(fit.shift)
    model, ckpt = load_checkpoint(tmp_path / "cal.pt")
    assert ckpt["history"] == [{"epoch": 1}] and ckpt["calibration"]["score"]["n"] == len(scores)
    assert ckpt["calibration"]["score"]["ece_after_in_sample"] < ckpt["calibration"]["score"]["ece_before"]

    images = np.random.default_rng(0).integers(0, 256, (2, 224, 224, 3), dtype=np.uint8)
    for name in ("m", "cal"):
        export_onnx(tmp_path / f"{name}.pt", tmp_path / f"{name}.onnx", check_images=images)
    x = images.transpose(0, 3, 1, 2).astype(np.float32)
    raw, cal = (ort.InferenceSession(str(tmp_path / f"{n}.onnx"), providers=["CPUExecutionProvider"])
                .run(["scores"], {"image": x})[0] for n in ("m", "cal"))
    np.testing.assert_allclose(cal, fit(raw), atol=1e-4)
    assert np.array_equal(np.argsort(-raw, axis=1)[:, :20], np.argsort(-cal, axis=1)[:, :20])  # ranking kept

    # calibrating again composes with the map the checkpoint holds
    _trials(tmp_path / "trials2.json", 1.0, 0.0)
    argv2 = ["calibrate", "--checkpoint", str(tmp_path / "cal.pt"), "--trials", str(tmp_path / "trials2.json"),
             "--out", str(tmp_path / "cal2.pt")]
    assert main(argv2) == 0
    again = json.loads(capsys.readouterr().out)
    assert again["score_scale"] != pytest.approx(printed["score_scale"])


def test_opening_scale_multiplies_the_exported_widths_only(tmp_path, capsys):
    save_checkpoint(tmp_path / "m.pt", build_model("multigrasp", ANCHORS))
    assert main(["calibrate", "--checkpoint", str(tmp_path / "m.pt"), "--opening-scale", "1.3",
                 "--out", str(tmp_path / "w.pt")]) == 0
    assert json.loads(capsys.readouterr().out)["opening_scale"] == 1.3
    assert load_checkpoint(tmp_path / "w.pt")[1]["calibration"] == {"opening_scale": 1.3}
    images = np.random.default_rng(1).integers(0, 256, (2, 224, 224, 3), dtype=np.uint8)
    for name in ("m", "w"):
        export_onnx(tmp_path / f"{name}.pt", tmp_path / f"{name}.onnx", check_images=images)
    x = images.transpose(0, 3, 1, 2).astype(np.float32)
    (r0, s0), (r1, s1) = (ort.InferenceSession(str(tmp_path / f"{n}.onnx"), providers=["CPUExecutionProvider"])
                          .run(["rects", "scores"], {"image": x}) for n in ("m", "w"))
    np.testing.assert_allclose(r1[..., 2], 1.3 * r0[..., 2], rtol=1e-5)
    np.testing.assert_array_equal(r1[..., [0, 1, 3, 4]], r0[..., [0, 1, 3, 4]])
    np.testing.assert_array_equal(s1, s0)
    for bad in (["--opening-scale", "9"], []):
        assert main(["calibrate", "--checkpoint", str(tmp_path / "m.pt"), *bad, "--out", str(tmp_path / "x.pt")]) == 2
    assert not (tmp_path / "x.pt").exists()


def test_refuses_a_reversing_fit_and_bad_inputs(tmp_path, capsys):
    save_checkpoint(tmp_path / "m.pt", build_model("multigrasp", ANCHORS))
    _trials(tmp_path / "rev.json", -2.0, 0.0)
    base = ["calibrate", "--checkpoint", str(tmp_path / "m.pt"), "--out", str(tmp_path / "o.pt"), "--trials"]
    assert main([*base, str(tmp_path / "rev.json")]) == 2
    assert "reverse the ranking" in capsys.readouterr().err
    (tmp_path / "empty.json").write_text(json.dumps({"trials": []}))
    assert main([*base, str(tmp_path / "empty.json")]) == 2
    assert "holds no trials" in capsys.readouterr().err
    save_checkpoint(tmp_path / "s.pt", build_model("singlegrasp", {"width_mult": 0.125}))
    assert main(["calibrate", "--checkpoint", str(tmp_path / "s.pt"), "--trials", str(tmp_path / "rev.json"),
                 "--out", str(tmp_path / "o.pt")]) == 2
    assert not (tmp_path / "o.pt").exists()


def test_reset_drops_the_calibration(tmp_path, capsys):
    save_checkpoint(tmp_path / "m.pt", build_model("multigrasp", ANCHORS))
    _trials(tmp_path / "trials.json", 0.5, -1.0)
    assert main(["calibrate", "--checkpoint", str(tmp_path / "m.pt"), "--opening-scale", "1.3", "--trials",
                 str(tmp_path / "trials.json"), "--out", str(tmp_path / "cal.pt")]) == 0
    assert main(["calibrate", "--checkpoint", str(tmp_path / "cal.pt"), "--reset", "--out",
                 str(tmp_path / "raw.pt")]) == 0
    printed = json.loads(capsys.readouterr().out.splitlines()[-1])
    assert (printed["opening_scale"], printed["score_scale"], printed["score_shift"]) == (1.0, 1.0, 0.0)
    raw, ckpt = load_checkpoint(tmp_path / "raw.pt")
    assert ckpt["calibration"] == {"reset_from": str(tmp_path / "cal.pt")}
    plain, _ = load_checkpoint(tmp_path / "m.pt")
    assert all((a == b).all() for a, b in zip(raw.state_dict().values(), plain.state_dict().values(), strict=True))
