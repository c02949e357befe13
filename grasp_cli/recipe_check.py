"""Every stage setting of a recipe checked against the command it becomes, before any stage runs.

A stage's settings are flags of a ``grasp`` command (``grasp_cli.recipe_stages.flags``) plus a few of the
stage's own; a key neither knows is a typo that would otherwise stop the run hours in, at that stage.
"""

from __future__ import annotations

import argparse
from typing import Any

from grasp_cli.recipe_spec import Recipe, RecipeError

# stage -> (the grasp command its settings are flags of, or None; the stage's own keys)
GRASP_STAGES: dict[str, tuple[tuple[str, ...] | None, set[str]]] = {
    "generate": (("sim", "generate"), {"proposer"}),
    "train": (("train",), {"reset-init"}),
    "calibrate": (None, {"opening", "trials", "symmetries"}),
    "export": (None, {"file", "symmetries"}),
    "choose": (("sim", "evaluate"), {"seeds", "against", "setups"}),
    "evaluate": (("sim", "evaluate"), {"seeds", "cornell", "against", "setups"}),
    "ship": (None, {"role", "alias", "figures", "default", "checkpoint"}),
}
# the detector's recipe starts from a trained checkpoint (docs/HISTORY.md: how v4 and v5 were trained)
DETECTOR_STAGES: dict[str, tuple[tuple[str, ...] | None, set[str]]] = {
    "export": (None, {"symmetries"}),
    "choose": (None, {"start", "scenes"}),
    "evaluate": (None, {"start", "scenes", "config", "scale", "thresholds", "nms"}),
    "ship": GRASP_STAGES["ship"],
}
# nested settings -> the command their keys are flags of, or their own keys
NESTED: dict[tuple[str, str], tuple[tuple[str, ...] | None, set[str]]] = {
    ("calibrate", "trials"): (("sim", "calibrate"), {"setups"}),
    ("calibrate", "opening"): (None, {"scales", "seed", "single", "clutter", "cell", "cell-trials"}),
    ("evaluate", "cornell"): (("evaluate",), {"data"}),
}


def _options(command: tuple[str, ...]) -> set[str]:
    """The long options of ``grasp COMMAND...``, without their dashes (``warmup-epochs``)."""
    from grasp_cli.main import build_parser

    parser: argparse.ArgumentParser = build_parser()
    for word in command:
        sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
        parser = sub.choices[word]
    return {s[2:] for a in parser._actions for s in a.option_strings if s.startswith("--")}


def _check(where: str, settings: dict[str, Any], command: tuple[str, ...] | None, own: set[str]) -> None:
    known = own | (_options(command) if command else set())
    unknown = sorted(k for k in settings if k.replace("_", "-") not in known)
    if unknown:
        via = f" or a flag of `grasp {' '.join(command)}`" if command else ""
        raise RecipeError(f"{where}: unknown setting(s) {unknown}; known: {', '.join(sorted(own))}{via}")


def check_settings(recipe: Recipe) -> None:
    """Raise :class:`RecipeError` naming the first setting that no stage or command knows (smoke ones too)."""
    table = DETECTOR_STAGES if recipe.model == "objdet" else GRASP_STAGES
    for stage in recipe.stages:
        if stage.kind not in table:
            raise RecipeError(f"{recipe.path}: stage {stage.kind} is not one of the {recipe.model} stages "
                              f"({', '.join(table)}; the detector trains with `grasp train --model objdet`, "
                              "docs/OBJECTS.md)")
        command, own = table[stage.kind]
        for label, settings in (("", stage.settings), (".smoke", stage.smoke)):
            where = f"{recipe.path}: stages.{stage.kind}{label}"
            _check(where, settings, command, own)
            if stage.kind == "ship" and not isinstance(settings.get("default", False), bool):
                raise RecipeError(f"{where}.default: true (this model becomes the store's default) or false, "
                                  f"not {settings['default']!r}")
            for key, value in settings.items():
                if (stage.kind, key) in NESTED and isinstance(value, dict):
                    _check(f"{where}.{key}", value, *NESTED[(stage.kind, key)])
