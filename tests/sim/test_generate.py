"""sim.generate via the CLI: a tiny multiprocess run, resume, settings check, reserved objects refused,
workers not capped, the generator options (clutter of 8, tools, object scale, camera height, a model's own
grasps)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from grasp.data import CornellDataset
from robot.calibration import load_calibration
from sim.cell.fingers import CELL_CONFIG
from sim.cli import main
from sim.planners import OnnxModel
from sim.spec import ToolSceneSpec, is_tool

SHARED_SCENES = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "sim-scenes"

TINY = [
    "--scenes",
    "2",
    "--min-objects",
    "1",
    "--max-objects",
    "2",
    "--antipodal",
    "2",
    "--random",
    "1",
    "--seed",
    "3",
    "--quiet",
]


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("gen")
    assert main(["generate", "--out", str(out), "--workers", "2", *TINY]) == 0
    return out


def test_generate_writes_a_cornell_dataset(dataset):
    ds = CornellDataset(dataset)
    assert len(ds) == 2
    total = 0
    for i in range(len(ds)):
        s = ds[i]
        assert s.image.shape == (224, 224, 3) and s.depth.shape == (224, 224)
        total += len(s.positives) + len(s.negatives)
    summary = json.loads((dataset / "summary.json").read_text())
    assert summary["scenes"] == 2 and summary["trials"] == total > 0
    assert summary["positives"] + summary["negatives"] == total
    assert (dataset / "pcd100000scene.json").exists() and (dataset / "pcd100001trials.json").exists()


def test_generate_resumes_and_extends(dataset, capsys):
    before = {p.name: p.stat().st_mtime_ns for p in dataset.glob("pcd*")}
    assert main(["generate", "--out", str(dataset), "--workers", "1", *TINY]) == 0
    assert {p.name: p.stat().st_mtime_ns for p in dataset.glob("pcd*")} == before  # nothing redone
    more = [a if TINY[i - 1] != "--scenes" else "3" for i, a in enumerate(TINY)]
    capsys.readouterr()
    assert main(["generate", "--out", str(dataset), *more]) == 0
    this_run = json.loads(capsys.readouterr().out.strip().splitlines()[-1])["this_run"]
    assert this_run["scenes"] == 1
    assert this_run["workers"] == os.cpu_count() and this_run["engine"] == "local"  # the default
    assert len(CornellDataset(dataset)) == 3
    for name, mtime in before.items():
        assert (dataset / name).stat().st_mtime_ns == mtime


def test_generate_refuses_other_settings(dataset, capsys):
    other = [a if TINY[i - 1] != "--seed" else "4" for i, a in enumerate(TINY)]
    assert main(["generate", "--out", str(dataset), *other]) == 2
    assert "other settings" in capsys.readouterr().err


@pytest.mark.parametrize("objects", ["900-999", "0-950", "duck", "named"])
def test_generate_refuses_evaluation_objects(tmp_path, capsys, objects):
    assert main(["generate", "--out", str(tmp_path / "x"), "--objects", objects, *TINY]) == 2
    assert "reserved for evaluation" in capsys.readouterr().err
    assert not (tmp_path / "x" / "pcd100000cpos.txt").exists()


def test_dataset_does_not_depend_on_workers(dataset, tmp_path):
    """Scene i depends on (seed, i) only: one worker writes byte-identical files to two workers."""
    single = tmp_path / "one"
    assert main(["generate", "--out", str(single), "--workers", "1", *TINY]) == 0
    files = sorted(p.name for p in single.glob("pcd*"))
    assert files and all((single / f).read_bytes() == (dataset / f).read_bytes() for f in files)


def test_building_the_cli_does_not_load_pybullet():
    """The main CLI mounts these subcommands for every command; pybullet prints to stdout when imported."""
    code = ("import argparse, sys\nfrom sim.cli import add_subcommands\n"
            "add_subcommands(argparse.ArgumentParser().add_subparsers())\nprint(sorted(m for m in sys.modules "
            "if m.split('.')[0] in ('pybullet', 'pybullet_utils', 'onnxruntime', 'cv2')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_workers_are_not_capped(dataset, tmp_path, capsys):
    """More workers than this machine's 2 cores are accepted and give the same files."""
    out = tmp_path / "three"
    three = [a if TINY[i - 1] != "--scenes" else "3" for i, a in enumerate(TINY)]
    assert main(["generate", "--out", str(out), "--workers", "3", *three]) == 0
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1])["this_run"]["workers"] == 3
    assert len(list(out.glob("pcd*"))) == 18
    files = sorted(p.name for p in dataset.glob("pcd*"))
    assert len(files) >= 12 and all((out / f).read_bytes() == (dataset / f).read_bytes() for f in files)


@pytest.mark.parametrize("workers", ["0", "-2", "two"])
def test_bad_worker_counts_are_refused(tmp_path, capsys, workers):
    with pytest.raises(SystemExit) as exc:
        main(["generate", "--out", str(tmp_path / "x"), "--workers", workers, *TINY])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "--workers" in err and ("at least 1" in err or "not an integer" in err)
    assert not (tmp_path / "x").exists()


def test_an_old_manifest_resumes(dataset):
    """Datasets made before the generator options existed (no such keys in the manifest) still resume."""
    path = dataset / "manifest.json"
    saved = path.read_text()
    newer = ("object_scale", "camera_height", "tool_fraction", "tool_classes", "closed_gap", "tip_clearance")
    old = {k: v for k, v in json.loads(saved).items() if k not in newer}
    path.write_text(json.dumps(old))
    try:
        assert main(["generate", "--out", str(dataset), "--workers", "1", *TINY]) == 0
    finally:
        path.write_text(saved)


def test_generator_options_clutter_of_8_tools_scale_camera(tmp_path):
    out = tmp_path / "options"
    args = ["--scenes", "1", "--min-objects", "8", "--max-objects", "8", "--antipodal", "1", "--random", "0",
            "--tools", "0.5", "--object-scale", "0.5-2.0", "--camera-height", "0.8-1.0", "--seed", "2",
            "--workers", "1", "--quiet"]
    assert main(["generate", "--out", str(out), *args]) == 0
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["max_objects"] == 8 and manifest["tool_fraction"] == 0.5
    assert manifest["object_scale"] == [0.5, 2.0] and manifest["camera_height"] == [0.8, 1.0]
    spec = ToolSceneSpec.load(out / "pcd100000scene.json")
    assert 0.8 <= spec.camera.distance <= 1.0
    tools = [o for o in spec.objects if is_tool(o)]
    assert tools and len(tools) < len(spec.objects) <= 8  # some settled out of view or off the table
    assert all(0.5 <= o.scale <= 2.0 for o in tools)
    trials = json.loads((out / "pcd100000trials.json").read_text())
    assert {t["target"] for t in trials} & {o.index for o in tools}  # tools were labelled by physics
    assert len(CornellDataset(out)) == 1


def test_the_cells_fingers_relabel_the_same_candidates(dataset, tmp_path):
    """``--fingers cell``: the same scenes and rectangles, executed with the fingers the simulated cell's
    calibration describes (its closed gap and table clearance)."""
    out = tmp_path / "cell"
    assert main(["generate", "--out", str(out), "--workers", "1", *TINY, "--fingers", "cell"]) == 0
    manifest = json.loads((out / "manifest.json").read_text())
    gripper = load_calibration(CELL_CONFIG).gripper
    assert manifest["closed_gap"] == gripper.min_opening > 0 and manifest["tip_clearance"] == gripper.table_clearance
    for name in ("pcd100000trials.json", "pcd100001trials.json"):
        full, narrow = (json.loads((d / name).read_text()) for d in (dataset, out))
        assert [t["rect"] for t in full] == [t["rect"] for t in narrow] and full
    assert main(["generate", "--out", str(out), "--workers", "1", *TINY]) == 2  # other fingers: refused


def test_a_model_labels_its_own_grasps(dataset, tmp_path, shipped_multigrasp):
    """``--model --model-grasps``: the net's top grasps are executed after the same per-object candidates; their
    labels carry the net's own widths (the executed ones over its opening scale)."""
    out = tmp_path / "onpolicy"
    assert main(["generate", "--out", str(out), "--workers", "1", *TINY, "--model", str(shipped_multigrasp),
                 "--model-grasps", "3"]) == 0
    scale = OnnxModel(shipped_multigrasp).opening_scale
    assert scale > 1  # the shipped net's widths carry an opening scale, so the division is tested
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["model"] == str(shipped_multigrasp) and manifest["n_model"] == 3
    summary = json.loads((out / "summary.json").read_text())
    assert "model" in summary["success_rate_by_kind"]
    for i in (0, 1):
        stem = f"pcd{100000 + i}"
        before = json.loads((dataset / f"{stem}trials.json").read_text())
        trials = json.loads((out / f"{stem}trials.json").read_text())
        assert [t for t in trials if t["kind"] != "model"] == before  # the per-object candidates are unchanged
        model = [t for t in trials if t["kind"] == "model"]
        assert len(model) == 3
        labels = np.concatenate([CornellDataset(out)[i].positives, CornellDataset(out)[i].negatives])
        for t in model:
            own = np.array([*t["rect"][:2], t["rect"][2] / scale, t["rect"][3]])
            assert np.abs(labels[:, :4] - own).max(axis=1).min() < 1e-2, (t, labels)


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--closed-gap", "0.2"], "closed_gap"),
        (["--tip-clearance", "-0.01"], "tip_clearance"),
        (["--fingers", "cell", "--closed-gap", "0.2"], "closed_gap"),  # the flag overrides the cell's gap
        (["--fingers", "no-such.yaml"], "cannot read calibration"),
        (["--object-scale", "2-1"], "LO <= HI"),
        (["--camera-height", "0.1-0.7"], "camera height"),
        (["--camera-height", "0.7-0.8", "--no-randomise"], "randomised"),
        (["--tools", "1.5"], "within 0-1"),
        (["--engine", "spark"], "invalid choice"),
        (["--ray-address", "auto"], "--engine ray"),
        (["--model-grasps", "3"], "model grasps need"),
        (["--model", "no-such.onnx", "--model-grasps", "3"], "no model file"),
    ],
)
def test_bad_generator_options_are_named(tmp_path, capsys, extra, message):
    try:
        code = main(["generate", "--out", str(tmp_path / "x"), *TINY, *extra])
    except SystemExit as exc:  # argparse
        code = exc.code
    assert code == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "x" / "pcd100000cpos.txt").exists()


@pytest.mark.skipif(not (SHARED_SCENES / "pcd100004trials.json").exists(), reason="no shared sim-scenes here")
def test_todays_generator_reproduces_the_shared_scenes(tmp_path):
    """The shared 3,000 scenes were made before the engines and options: their scene 4 comes out unchanged."""
    manifest = json.loads((SHARED_SCENES / "manifest.json").read_text())
    out = tmp_path / "again"
    args = ["--scenes", "5", "--min-objects", str(manifest["min_objects"]),
            "--max-objects", str(manifest["max_objects"]), "--objects", manifest["objects"],
            "--seed", str(manifest["seed"]), "--physics", manifest["physics"], "--quiet"]
    for i in range(4):  # only scene 4 (one object, 12 trials) is generated
        (out / f"pcd10000{i}cpos.txt").parent.mkdir(exist_ok=True)
        (out / f"pcd10000{i}cpos.txt").write_text("")
    assert main(["generate", "--out", str(out), "--workers", "1", *args]) == 0
    # Equal up to the last bits of a float: SIMD paths differ between CPUs in the final ulp (a width of
    # 47.49999973853357 here against 47.499999738533575 in the shared file); every other value exactly.
    for suffix in ("scene.json", "trials.json"):
        _assert_same_values(json.loads((out / f"pcd100004{suffix}").read_text()),
                            json.loads((SHARED_SCENES / f"pcd100004{suffix}").read_text()))
    for suffix in ("cpos.txt", "cneg.txt"):
        ours, shared = ((d / f"pcd100004{suffix}").read_text().split() for d in (out, SHARED_SCENES))
        assert len(ours) == len(shared) > 0
        np.testing.assert_allclose(np.array(ours, float), np.array(shared, float), rtol=FLOAT_RTOL, atol=0)


FLOAT_RTOL = 1e-12


def _assert_same_values(a, b, where: str = "") -> None:
    """Equal JSON values; floats within FLOAT_RTOL."""
    if isinstance(a, float) or isinstance(b, float):
        assert a == pytest.approx(b, rel=FLOAT_RTOL, abs=0), where
    elif isinstance(a, dict):
        assert isinstance(b, dict) and sorted(a) == sorted(b), where
        for k in a:
            _assert_same_values(a[k], b[k], f"{where}.{k}")
    elif isinstance(a, list):
        assert isinstance(b, list) and len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _assert_same_values(x, y, f"{where}[{i}]")
    else:
        assert a == b, where


def test_a_scene_that_cannot_be_drawn_is_skipped_not_fatal(tmp_path, monkeypatch):
    """Scene 1's draws all fail: the run goes on, scene 1 keeps its reason, and a resume does not retry it."""
    import sim.generate as gen
    from sim.scene import EmptySceneError

    cfg = gen.GenerateConfig(scenes=3, min_objects=1, max_objects=1, n_antipodal=1, n_random=0, seed=3)
    bad_seed = gen.scene_seeds(cfg.seed, 1)[0]
    real = gen.make_scene

    def flaky(world, seed, *args, **kwargs):
        if seed == bad_seed:
            raise EmptySceneError(f"scene seed {seed}: no object came to rest in view after 5 draws")
        return real(world, seed, *args, **kwargs)

    monkeypatch.setattr(gen, "make_scene", flaky)
    summary = gen.generate(cfg, tmp_path, workers=1, progress=False)  # one worker: in this process
    assert summary["scenes"] == 2 and summary["skipped_scenes"] == [1]
    assert str(bad_seed) in json.loads((tmp_path / "pcd100001skipped.json").read_text())["reason"]
    assert not (tmp_path / "pcd100001r.png").exists()
    assert len(CornellDataset(tmp_path)) == 2
    monkeypatch.setattr(gen, "make_scene", real)
    again = gen.generate(cfg, tmp_path, workers=1, progress=False)
    assert "this_run" not in again and again["skipped_scenes"] == [1]
