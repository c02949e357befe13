"""Reading and checking recipe files (grasp_cli.recipe_spec): the shipped recipes load, bad ones say what is wrong."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from grasp_cli.recipe_spec import STAGE_KINDS, RecipeError, load_recipe, objects_of

REPO = Path(__file__).resolve().parents[2]
RECIPES = sorted((REPO / "recipes").glob("*.yaml"))


def write(tmp_path: Path, recipe: dict, name: str = "r.yaml") -> Path:
    path = tmp_path / "recipes" / name
    path.parent.mkdir(exist_ok=True)
    path.write_text(yaml.safe_dump(recipe, sort_keys=False))
    return path


def minimal(tmp_path: Path, **changes) -> dict:
    (tmp_path / "parent.pt").write_bytes(b"")
    return {"name": "r", "model": "multigrasp", "version": 1, "parent": "parent.pt",
            "splits": {"cornell": "object", "validation": "validation"},
            "stages": {"train": {"lr": 1e-3}, "evaluate": {"objects": "validation", "seeds": [1]}}, **changes}


@pytest.mark.parametrize("path", RECIPES, ids=[p.name for p in RECIPES])
def test_every_recipe_loads(path):
    recipe = load_recipe(path)
    assert recipe.stage_names() and set(recipe.stage_names()) <= set(STAGE_KINDS)


def test_every_shipped_model_has_a_recipe_that_ships_it_as_listed():
    from grasp import manifest

    for entry in manifest.load().entries:
        recipe = load_recipe(REPO / entry.recipe)
        ship = recipe.stages[-1]
        assert ship.kind == "ship", entry.recipe
        assert (ship.settings["alias"], ship.settings["role"]) == (entry.alias, entry.role), entry.recipe
        assert (f"{recipe.model}-v{recipe.version}", recipe.version) == (entry.name, entry.version), entry.recipe


def test_split_names_resolve_through_the_module_that_defines_them(tmp_path):
    from sim.objects import VALIDATION_IDS

    recipe = load_recipe(write(tmp_path, minimal(tmp_path)))
    assert objects_of(recipe, "validation") == f"{VALIDATION_IDS.start}-{VALIDATION_IDS.stop - 1}"
    with pytest.raises(RecipeError, match="not one of the recipe's splits"):
        objects_of(recipe, "held-out")


def test_smoke_overrides_replace_their_keys_and_change_the_hash(tmp_path):
    raw = minimal(tmp_path)
    raw["stages"]["train"]["smoke"] = {"epochs": 1}
    recipe = load_recipe(write(tmp_path, raw))
    train = recipe.stages[0]
    assert train.effective(True) == {"lr": 1e-3, "epochs": 1} and train.effective(False) == {"lr": 1e-3}
    assert recipe.digests(True)["train"] != recipe.digests(False)["train"]


def test_a_changed_stage_changes_the_hash_of_every_later_stage_only(tmp_path):
    before = load_recipe(write(tmp_path, minimal(tmp_path))).digests(False)
    raw = minimal(tmp_path)
    raw["stages"]["train"]["lr"] = 2e-3
    after = load_recipe(write(tmp_path, raw)).digests(False)
    assert after["train"] != before["train"] and after["evaluate"] != before["evaluate"]
    raw["stages"]["evaluate"]["seeds"] = [2]
    last = load_recipe(write(tmp_path, raw)).digests(False)
    assert last["train"] == after["train"] and last["evaluate"] != after["evaluate"]


@pytest.mark.parametrize(("change", "message"), [
    ({"stages": {"train": {}, "polish": {}}}, "unknown stage 'polish'"),
    ({"splits": {"validation": "validaton"}}, "unknown split name 'validaton'"),
    ({"splits": {"cornell": "scene"}}, "unknown split name 'scene'"),
    ({"stages": {"evaluate": {"objects": "held-out"}}}, "'held-out' is not one of the recipe's splits"),
    ({"parent": "models/checkpoints/nope.pt"}, "parent models/checkpoints/nope.pt does not exist"),
    ({"model": "resnet"}, "model 'resnet' is none of"),
    ({"colour": "blue"}, r"unknown field\(s\) \['colour'\]"),
])
def test_bad_recipes_fail_with_what_is_wrong(tmp_path, change, message):
    with pytest.raises(RecipeError, match=message):
        load_recipe(write(tmp_path, minimal(tmp_path, **change)))


def test_a_parent_recipe_is_checked_too(tmp_path):
    write(tmp_path, minimal(tmp_path, stages={"polish": {}}), "base.yaml")
    with pytest.raises(RecipeError, match="base.yaml: unknown stage 'polish'"):
        load_recipe(write(tmp_path, minimal(tmp_path, parent="recipes/base.yaml")))


def test_a_missing_recipe_file_is_named(tmp_path):
    with pytest.raises(RecipeError, match="does not exist"):
        load_recipe(tmp_path / "nope.yaml")
