"""A recipe file (``recipes/*.yaml``): how one shipped model is made, read and checked before anything runs.

A recipe names its model (``model``: the architecture, ``version``: the version it ships as), its ``parent``
(a checkpoint, or another recipe whose run made it), its ``data`` (folders and how often each is repeated), its
``splits`` by name (object ids: :data:`sim.objects.OBJECT_SPLITS`; Cornell: :data:`grasp.data.splits.SPLIT_KINDS`)
and its ``stages`` in order, each with its settings and the ``smoke`` overrides of a shortened run.  Paths are
relative to the repository root, the folder that holds ``recipes/``.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from grasp.data.splits import SPLIT_KINDS

# the stages a recipe may list (each at most once, in the order it lists them); grasp_cli.recipe_stages runs them
STAGE_KINDS = ("generate", "train", "calibrate", "export", "choose", "evaluate", "ship")
ARCHS = ("multigrasp", "singlegrasp", "objdet")
TOP_LEVEL = {"name", "description", "model", "version", "parent", "data", "parity", "splits", "stages", "smoke"}
CORNELL_ROLE = "cornell"  # the splits entry naming a grasp.data.splits kind; every other entry names object ids
HASH_CHARS = 16


class RecipeError(ValueError):
    """A recipe that cannot run; the message names the file and the field."""


@dataclass(frozen=True)
class DataRoot:
    """One training data folder, repeated ``repeat`` times an epoch (``stage: generate``: the generated scenes)."""

    path: str
    repeat: int = 1


@dataclass(frozen=True)
class Stage:
    kind: str
    settings: dict[str, Any]
    smoke: dict[str, Any] = field(default_factory=dict)

    def effective(self, smoke: bool) -> dict[str, Any]:
        """The settings a run uses: with ``smoke``, each smoke override replaces its key."""
        return {**self.settings, **self.smoke} if smoke else dict(self.settings)


@dataclass(frozen=True)
class Recipe:
    path: Path
    name: str
    model: str
    version: str
    parent: str | None
    data: tuple[DataRoot, ...]
    splits: dict[str, str]
    stages: tuple[Stage, ...]
    smoke_data: tuple[DataRoot, ...] | None = None
    parity: str | None = None  # the images that drive every export's parity check (a Cornell-format folder)

    @property
    def root(self) -> Path:
        """The repository root: the recipe's paths are relative to it."""
        return self.path.resolve().parent.parent

    def resolve(self, path: str | Path) -> Path:
        p = Path(path)
        return p if p.is_absolute() else self.root / p

    def stage_names(self) -> list[str]:
        return [s.kind for s in self.stages]

    def training_data(self, smoke: bool) -> tuple[DataRoot, ...]:
        return self.smoke_data if smoke and self.smoke_data is not None else self.data

    def digests(self, smoke: bool) -> dict[str, str]:
        """Each stage's settings hash, chained: a stage's hash changes when an earlier stage's does."""
        head = {"model": self.model, "version": self.version, "parent": self.parent, "splits": self.splits,
                "parity": self.parity,
                "data": [vars(d) for d in self.training_data(smoke)], "smoke": smoke}
        previous = _digest(head)
        out = {}
        for stage in self.stages:
            previous = out[stage.kind] = _digest({"previous": previous, "settings": stage.effective(smoke)})
        return out


def _digest(value: Any) -> str:
    return hashlib.sha256(json.dumps(value, sort_keys=True, default=str).encode()).hexdigest()[:HASH_CHARS]


def load_recipe(path: str | Path) -> Recipe:
    """Read and check a recipe file; raises :class:`RecipeError` saying what is wrong and where."""
    path = Path(path)
    if not path.is_file():
        raise RecipeError(f"recipe {path} does not exist")
    try:
        raw = yaml.safe_load(path.read_text())
    except yaml.YAMLError as e:
        raise RecipeError(f"{path}: not valid YAML: {e}") from None
    if not isinstance(raw, dict):
        raise RecipeError(f"{path}: a recipe is a mapping of {sorted(TOP_LEVEL)}")
    unknown = set(raw) - TOP_LEVEL
    if unknown:
        raise RecipeError(f"{path}: unknown field(s) {sorted(unknown)}; known: {sorted(TOP_LEVEL)}")
    for key in ("name", "model", "version", "stages"):
        if key not in raw:
            raise RecipeError(f"{path}: missing field {key!r}")
    if raw["model"] not in ARCHS:
        raise RecipeError(f"{path}: model {raw['model']!r} is none of {ARCHS}")
    smoke = raw.get("smoke") or {}
    recipe = Recipe(path=path, name=str(raw["name"]), model=raw["model"], version=str(raw["version"]),
                    parent=raw.get("parent"), data=_data(path, raw.get("data") or []),
                    splits=_splits(path, raw.get("splits") or {}), stages=_stages(path, raw["stages"]),
                    smoke_data=_data(path, smoke["data"]) if "data" in smoke else None, parity=raw.get("parity"))
    from grasp_cli.recipe_check import check_settings

    check_settings(recipe)
    _check_objects(recipe)
    _check_parent(recipe)
    return recipe


def _data(path: Path, items: list) -> tuple[DataRoot, ...]:
    roots = []
    for item in items:
        entry = {"path": item} if isinstance(item, str) else item
        if not isinstance(entry, dict) or set(entry) - {"path", "repeat", "stage"} or not entry.keys() & {"path",
                                                                                                          "stage"}:
            raise RecipeError(f"{path}: data entry {item!r} is not a folder or {{path|stage, repeat}}")
        if "stage" in entry and entry["stage"] != "generate":
            raise RecipeError(f"{path}: data entry {item!r}: only the generate stage's scenes can be data")
        roots.append(DataRoot(entry.get("path", "stage:generate"), int(entry.get("repeat", 1))))
    return tuple(roots)


def _splits(path: Path, splits: dict) -> dict[str, str]:
    from sim.objects import OBJECT_SPLITS

    for role, name in splits.items():
        known = SPLIT_KINDS if role == CORNELL_ROLE else tuple(OBJECT_SPLITS)
        where = "grasp.data.splits.SPLIT_KINDS" if role == CORNELL_ROLE else "sim.objects.OBJECT_SPLITS"
        if name not in known:
            raise RecipeError(f"{path}: splits.{role}: unknown split name {name!r}; known: {', '.join(known)} "
                              f"({where})")
    return dict(splits)


def _stages(path: Path, stages: Any) -> tuple[Stage, ...]:
    if not isinstance(stages, dict) or not stages:
        raise RecipeError(f"{path}: stages is a mapping of stage name to settings, in order, from {STAGE_KINDS}")
    out = []
    for kind, settings in stages.items():
        if kind not in STAGE_KINDS:
            raise RecipeError(f"{path}: unknown stage {kind!r}; stages are {', '.join(STAGE_KINDS)}")
        settings = dict(settings or {})
        smoke = settings.pop("smoke", None) or {}
        out.append(Stage(kind, settings, smoke))
    return tuple(out)


def _check_objects(recipe: Recipe) -> None:
    """Every stage's ``objects`` is a split the recipe declares (so every object id comes from its split's name)."""
    declared = set(recipe.splits.values())

    def check(settings: dict, where: str) -> None:
        name = settings.get("objects")
        if name is not None and name not in declared:
            raise RecipeError(f"{recipe.path}: {where}.objects: {name!r} is not one of the recipe's splits "
                              f"({', '.join(sorted(declared)) or 'none declared'})")
        for key, value in settings.items():
            if isinstance(value, dict):
                check(value, f"{where}.{key}")

    for stage in recipe.stages:
        check(stage.settings, f"stages.{stage.kind}")
        check(stage.smoke, f"stages.{stage.kind}.smoke")


def _check_parent(recipe: Recipe) -> None:
    if recipe.parent is None:
        return
    parent = recipe.resolve(recipe.parent)
    if not parent.exists():
        raise RecipeError(f"{recipe.path}: parent {recipe.parent} does not exist (a checkpoint, or a recipe file)")
    if parent.suffix in (".yaml", ".yml"):
        load_recipe(parent)


def objects_of(recipe: Recipe, name: str) -> str:
    """The ``--objects`` value of a split name (checked on load)."""
    from sim.objects import split_objects

    if name not in recipe.splits.values():
        raise RecipeError(f"{recipe.path}: {name!r} is not one of the recipe's splits")
    return split_objects(name)
