"""The recipes' stages against what made the shipped models: each train stage's ``grasp train`` settings are the
ones saved in the shipped checkpoint it reproduces (grasp_cli.recipe_stages.train_argv through the real parser)."""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

import pytest

from grasp_cli.main import build_parser
from grasp_cli.recipe_spec import load_recipe
from grasp_cli.recipe_stages import Context, flags, parent_checkpoint, train_argv
from grasp_cli.train import config_from_args

REPO = Path(__file__).resolve().parents[2]
# fields a fine-tune does not use: its architecture, anchors and frozen layers come from --init
INIT_FIXES = {"anchor_design", "num_anchors", "freeze_layers", "backbone_weights", "model"}
PER_RUN = {"out", "init", "data"}  # where the run wrote and read: compared by folder name below
# fields only the other network reads (TrainConfig's "multigrasp:" and "singlegrasp:" fields)
OTHER_NET = {"singlegrasp": {"anchor_design", "num_anchors", "ignore_radius", "multi_loss"}, "multigrasp": {"loss"}}
# fields newer than the shipped checkpoints (the shared loop's, with the detector): what those runs did is the default
NEWER = {"warmup_steps": 0, "time_limit_s": 0.0, "teacher": {}}
NEWER_AUGMENT = {"mirror": 0.0}  # augmentation newer than them: off, as it was


def shipped_train_config(source: str) -> dict:
    path = REPO / source
    if path.suffix == ".onnx":
        from grasp.onnx_contract import open_session

        return json.loads(open_session(path).get_modelmeta().custom_metadata_map["train_config"])
    import torch

    return torch.load(path, weights_only=True)["train_config"]


def plain(value):
    return json.loads(json.dumps(value))  # tuples as lists, as a checkpoint's JSON metadata has them


@pytest.mark.parametrize(("recipe", "shipped", "generated"), [
    ("multigrasp-base.yaml", "models/checkpoints/multigrasp-v3.pt", None),
    ("multigrasp.yaml", "models/checkpoints/multigrasp-v4.pt", None),
    ("multigrasp-avg.yaml", "models/checkpoints/multigrasp-v8.pt", "runs/sim-onpolicy-v8"),
    ("singlegrasp.yaml", "models/singlegrasp-v3.onnx", None),
])
def test_the_train_stage_is_what_trained_the_shipped_model(tmp_path, recipe, shipped, generated):
    r = load_recipe(REPO / "recipes" / recipe)
    ctx = Context(r, tmp_path, smoke=False, outputs={"generate": {"data": generated}} if generated else {})
    stage = next(s for s in r.stages if s.kind == "train")
    init = parent_checkpoint(r)
    ours = asdict(config_from_args(build_parser().parse_args(train_argv(ctx, stage.effective(False), init))))
    theirs = {**NEWER, **shipped_train_config(shipped)}
    theirs["augment"] = {**NEWER_AUGMENT, **theirs["augment"]}
    theirs["data_repeat"] = theirs["data_repeat"] or [1] * len(theirs["data"])  # [] is once each
    ignored = PER_RUN | OTHER_NET[r.model] | (INIT_FIXES if init else set())
    differing = {k: (ours[k], theirs.get(k)) for k in ours
                 if k not in ignored and plain(ours[k]) != plain(theirs.get(k))}
    assert differing == {}
    assert [Path(d).name for d in ours["data"]] == [Path(d).name for d in theirs["data"]]
    assert (init is None) == (theirs["init"] is None)


def test_the_smoke_settings_shorten_the_same_command(tmp_path):
    r = load_recipe(REPO / "recipes" / "multigrasp.yaml")
    stage = next(s for s in r.stages if s.kind == "train")
    full, smoke = (train_argv(Context(r, tmp_path, smoke=s), stage.effective(s), None) for s in (False, True))
    assert full[: full.index("--out")] == smoke[: smoke.index("--out")]
    assert "--max-steps" in smoke and "--max-steps" not in full


def test_flags_spell_settings_as_the_command_line_does():
    assert flags({"warmup-epochs": 0.1, "model_grasps": 8, "augment": {"scale_range": [0.6, 1.6]}, "quiet": True,
                  "no-augment": False, "seeds": [1, 2]}) == [
        "--warmup-epochs", "0.1", "--model-grasps", "8", "--augment", '{"scale_range": [0.6, 1.6]}', "--quiet",
        "--seeds", "1", "2"]


def test_a_parent_recipe_gives_the_checkpoint_its_finished_run_made(tmp_path):
    (tmp_path / "recipes").mkdir()
    (tmp_path / "recipes" / "base.yaml").write_text("name: base\nmodel: multigrasp\nversion: 1\nstages: {train: {}}\n")
    (tmp_path / "recipes" / "child.yaml").write_text(
        "name: child\nmodel: multigrasp\nversion: 2\nparent: recipes/base.yaml\nstages: {train: {}}\n")
    child = load_recipe(tmp_path / "recipes" / "child.yaml")
    with pytest.raises(ValueError, match="run `grasp recipe run recipes/base.yaml` first"):
        parent_checkpoint(child)
    done = tmp_path / "runs" / "base" / "train" / "done.json"
    done.parent.mkdir(parents=True)
    done.write_text(json.dumps({"outputs": {"checkpoint": "runs/base/train/best.pt", "figures": []}}))
    assert parent_checkpoint(child) == "runs/base/train/best.pt"


@pytest.mark.slow
def test_evaluate_runs_every_setup_family_and_the_against_models_on_the_same_scenes(tmp_path):
    from grasp_cli.recipe_stages import evaluate

    r = load_recipe(REPO / "recipes" / "multigrasp-distilled.yaml")
    ctx = Context(r, tmp_path, smoke=False, outputs={"export": {"onnx": str(REPO / "models/multigrasp-v10.onnx")}})
    settings = {"objects": "held-out", "seeds": [3], "single": 2, "clutter": 0, "baselines": "heuristic",
                "physics": "randomised", "setups": [None, "wide"],
                "against": {"other": {"onnx": str(REPO / "models/multigrasp-v10.onnx")}}}
    result = evaluate(ctx, settings)
    assert set(result) >= {"heldout", "heldout-wide"}
    for key in ("heldout", "heldout-wide"):
        table = json.loads(Path(result[key]).read_text())["planners"]
        assert set(table) == {"v10", "other", "heuristic"}
        # the same model on the same scenes: the same figures
        assert table["other"]["single_success"] == table["v10"]["single_success"]
    wide = json.loads((tmp_path / "evaluate" / "v10-wide-s3" / "results.json").read_text())
    nominal = json.loads((tmp_path / "evaluate" / "v10-s3" / "results.json").read_text())
    assert wide["config"]["setup"] == "wide" and nominal["config"]["setup"] is None
