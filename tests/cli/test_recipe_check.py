"""A recipe's stage settings checked against the commands they become (grasp_cli.recipe_check), before any runs."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from grasp_cli.recipe_spec import RecipeError, load_recipe


def recipe(tmp_path: Path, model: str = "multigrasp", **stages) -> Path:
    path = tmp_path / "recipes" / "r.yaml"
    path.parent.mkdir(exist_ok=True)
    path.write_text(yaml.safe_dump({"name": "r", "model": model, "version": 1,
                                    "splits": {"validation": "validation"}, "stages": stages}, sort_keys=False))
    return path


def test_flags_of_the_stage_command_and_the_stage_own_keys_pass(tmp_path):
    loaded = load_recipe(recipe(tmp_path, train={"lr": 1e-3, "warmup-epochs": 0.1, "reset-init": True,
                                                 "smoke": {"max-steps": 2}},
                                calibrate={"opening": 1.3, "trials": {"objects": "validation", "ranks": 3}},
                                evaluate={"seeds": [1], "single": 2, "cornell": {"val-fraction": 0.1}},
                                generate={"model_grasps": 2, "proposer": {"checkpoint": "x.pt"}},
                                ship={"role": "grasp", "alias": "multi", "default": True}))
    assert loaded.stage_names() == ["train", "calibrate", "evaluate", "generate", "ship"]


@pytest.mark.parametrize(("stages", "message"), [
    ({"train": {"lrr": 1e-3}}, r"stages.train: unknown setting\(s\) \['lrr'\].*a flag of `grasp train`"),
    ({"train": {"smoke": {"max-step": 2}}}, r"stages.train.smoke: unknown setting\(s\) \['max-step'\]"),
    ({"calibrate": {"trials": {"rank": 3}}}, r"stages.calibrate.trials: .*\['rank'\].*`grasp sim calibrate`"),
    ({"calibrate": {"opening": {"scale": [1.0]}}}, r"stages.calibrate.opening: .*\['scale'\]; known: cell"),
    ({"ship": {"alias": "multi", "colour": "red"}}, r"stages.ship: unknown setting\(s\) \['colour'\]"),
    ({"ship": {"alias": "multi", "default": "multi-avg"}}, r"stages.ship.default: true \(this .*not 'multi-avg'"),
])
def test_an_unknown_setting_is_named_with_what_is_known(tmp_path, stages, message):
    with pytest.raises(RecipeError, match=message):
        load_recipe(recipe(tmp_path, **stages))


def test_the_detector_recipe_has_no_train_stage(tmp_path):
    with pytest.raises(RecipeError, match="stage train is not one of the objdet stages.*grasp train --model objdet"):
        load_recipe(recipe(tmp_path, "objdet", train={}))
