"""``grasp recipe run``: the shipped multi-grasp recipe's smoke run end to end, its resume, and its refusals."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

REPO = Path(__file__).resolve().parents[2]
RECIPE = REPO / "recipes" / "multigrasp.yaml"
SHARED = REPO.parent / "shared" / "data"
STAGES = ["train", "calibrate", "export", "evaluate"]

needs_data = pytest.mark.skipif(not (SHARED / "sim-scenes").is_dir(), reason=f"shared data not found at {SHARED}")


def grasp(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "grasp_cli.main", *args], capture_output=True, text=True,
                          cwd=cwd, timeout=900)


def copy_recipe(tmp_path: Path, edit=None) -> Path:
    """The shipped recipe with its paths made absolute (so that it runs from tmp_path/recipes/), edited."""
    raw = yaml.safe_load(RECIPE.read_text())
    raw["parent"] = str(REPO / raw["parent"])
    raw["parity"] = str((REPO / raw["parity"]).resolve())
    raw["data"] = [{**d, "path": str((REPO / d["path"]).resolve())} for d in raw["data"]]
    if edit:
        edit(raw)
    path = tmp_path / "recipes" / "multigrasp.yaml"
    path.parent.mkdir(exist_ok=True)
    path.write_text(yaml.safe_dump(raw, sort_keys=False))
    return path


def stage_lines(stdout: str) -> dict[str, str]:
    """{stage: its last progress line's state}, from lines like ``[2/4] calibrate: finished (12 s), skipped``."""
    return {line.split("] ")[1].split(":")[0]: line.split(": ", 1)[1]
            for line in stdout.splitlines() if line.startswith("[")}


@pytest.mark.slow
@needs_data
def test_smoke_run_exports_a_contract_model_and_a_rerun_resumes(tmp_path):
    from export.onnx_export import check_contract
    from grasp.onnx_contract import open_session

    recipe, run = copy_recipe(tmp_path), tmp_path / "run"
    proc = grasp("recipe", "run", str(recipe), "--smoke", "--out", str(run), cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert list(stage_lines(proc.stdout)) == STAGES
    assert all(state.startswith("done in") for state in stage_lines(proc.stdout).values())
    onnx = run / "export" / "multigrasp.onnx"
    assert f"onnx: {onnx}" in proc.stdout  # where each output went is printed
    meta = open_session(onnx).get_modelmeta().custom_metadata_map
    assert (meta["model_name"], meta["model_version"]) == ("multigrasp", "4")
    check_contract(onnx, int(meta["input_size"]))
    calibrated = json.loads((run / "calibrate" / "done.json").read_text())["outputs"]
    assert Path(calibrated["checkpoint"]).name == "calibrated.pt" and calibrated["opening_scale"] in (1.0, 1.3)
    assert (run / "evaluate" / "heldout.json").is_file() and (run / "evaluate" / "cornell.json").is_file()
    assert not (tmp_path / "models").exists()  # no ship stage without --ship

    written = onnx.stat().st_mtime_ns
    again = grasp("recipe", "run", str(recipe), "--smoke", "--out", str(run), cwd=tmp_path)
    assert again.returncode == 0, again.stderr[-3000:]
    assert all(state.endswith("skipped") for state in stage_lines(again.stdout).values())
    assert onnx.stat().st_mtime_ns == written
    show = grasp("recipe", "show", str(recipe), "--smoke", "--out", str(run), cwd=tmp_path)
    assert show.returncode == 0 and [line.split()[:2] for line in show.stdout.splitlines()[1:]] == [
        [stage, "finished"] for stage in STAGES] + [["ship", "to"]]

    def fewer_scenes(raw):
        raw["stages"]["evaluate"]["smoke"]["single"] = 1

    changed = grasp("recipe", "run", str(copy_recipe(tmp_path, fewer_scenes)), "--smoke", "--out", str(run),
                    cwd=tmp_path)
    assert changed.returncode == 0, changed.stderr[-3000:]
    states = stage_lines(changed.stdout)
    assert [s for s in STAGES if states[s].endswith("skipped")] == ["train", "calibrate", "export"]
    assert states["evaluate"].startswith("done in")
    assert json.loads((run / "evaluate" / "done.json").read_text())["settings"]["single"] == 1


def test_a_bad_recipe_is_refused_before_anything_runs(tmp_path):
    def unknown_split(raw):
        raw["splits"]["validation"] = "validate"

    proc = grasp("recipe", "run", str(copy_recipe(tmp_path, unknown_split)), "--out", str(tmp_path / "run"),
                 cwd=tmp_path)
    assert proc.returncode == 2
    assert "unknown split name 'validate'" in proc.stderr and "sim.objects.OBJECT_SPLITS" in proc.stderr
    assert not (tmp_path / "run").exists()


def test_from_and_until_name_the_recipes_stages(tmp_path):
    proc = grasp("recipe", "run", str(copy_recipe(tmp_path)), "--until", "polish", "--out", str(tmp_path / "run"),
                 cwd=tmp_path)
    assert proc.returncode == 2 and "--until polish: the recipe's stages are train, calibrate" in proc.stderr


def test_from_needs_the_earlier_stages_finished(tmp_path):
    proc = grasp("recipe", "run", str(copy_recipe(tmp_path)), "--from", "export", "--out", str(tmp_path / "run"),
                 cwd=tmp_path)
    assert proc.returncode == 2 and "stage train before it has not finished" in proc.stderr


@pytest.mark.slow
@needs_data
def test_the_ship_stage_lists_the_model_and_refuses_to_replace_it_unless_forced(tmp_path):
    from grasp import manifest

    def the_default(raw):
        raw["stages"]["ship"]["default"] = True  # a new store needs its default: this model

    recipe, run, store = copy_recipe(tmp_path, the_default), tmp_path / "run", tmp_path / "store"
    refused = grasp("recipe", "run", str(recipe), "--smoke", "--ship", cwd=tmp_path)
    assert refused.returncode == 2 and "never ships into models/" in refused.stderr
    first = grasp("recipe", "run", str(recipe), "--smoke", "--ship", "--models-dir", str(store), "--out", str(run),
                  cwd=tmp_path)
    assert first.returncode == 0, first.stderr[-3000:]
    entry = manifest.load(store).entry("multi")
    assert (entry.name, entry.file, entry.version) == ("multigrasp-v4", "multigrasp-v4.onnx", "4")
    assert manifest.load(store).default == "multi"  # the ship stage's default: true
    assert entry.recipe == "recipes/multigrasp.yaml" and (store / entry.checkpoint).is_file()
    assert (store / entry.file).read_bytes() == (run / "export" / "multigrasp.onnx").read_bytes()
    top1 = json.loads((run / "evaluate" / "cornell.json").read_text())["summary"]["top1"]
    assert entry.figures["cornell_validation_top1"] == f"{100 * top1:.1f} %"
    assert entry.figures["sim_heldout_single"].endswith(" ± 0.0")  # one smoke seed

    again = grasp("recipe", "run", str(recipe), "--smoke", "--ship", "--from", "ship", "--models-dir", str(store),
                  "--out", str(run), cwd=tmp_path)
    assert again.returncode == 2 and "multigrasp-v4.onnx is already shipped" in again.stderr
    assert "--force" in again.stderr
    forced = grasp("recipe", "run", str(recipe), "--smoke", "--ship", "--force", "--from", "ship",
                   "--models-dir", str(store), "--out", str(run), cwd=tmp_path)
    assert forced.returncode == 0, forced.stderr[-3000:]
    assert [e.name for e in manifest.load(store).entries] == ["multigrasp-v4"]
