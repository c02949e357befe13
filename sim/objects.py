"""The object catalogue: pybullet_data's ``random_urdfs`` and named objects, and the train / eval split.

Training and tuning use ``random_urdfs`` ids 000-899 only (:data:`TRAIN_IDS`).
Ids 900-999 and the named objects of ``pybullet_data`` are reserved for
independent evaluation; :func:`check_training_objects` raises
:class:`ReservedObjectError` when a data-generation run asks for them.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import pybullet_data

N_RANDOM_URDFS = 1000
TRAIN_IDS = range(0, 900)
EVAL_IDS = range(900, 1000)
VALIDATION_IDS = range(800, 900)  # of the training ids: where recipes, thresholds and scales are chosen
VALIDATION_OBJECTS = f"{VALIDATION_IDS.start}-{VALIDATION_IDS.stop - 1}"  # the same as an --objects value
ID_POOLS = {"held-out": EVAL_IDS, "validation": VALIDATION_IDS}  # by name, for command lines
TRAINING_IDS = range(TRAIN_IDS.start, VALIDATION_IDS.start)  # of the training ids: what nets are trained on
# every named id range, for recipes (recipes/*.yaml name their splits; grasp_cli.recipe_spec resolves them)
OBJECT_SPLITS = {"training": TRAINING_IDS, "trainable": TRAIN_IDS, **ID_POOLS}


def split_objects(name: str) -> str:
    """The ``--objects`` value (``"800-899"``) of a named split of :data:`OBJECT_SPLITS`."""
    if name not in OBJECT_SPLITS:
        raise ValueError(f"unknown object split {name!r}; known: {', '.join(OBJECT_SPLITS)} "
                         "(sim.objects.OBJECT_SPLITS)")
    ids = OBJECT_SPLITS[name]
    return f"{ids.start}-{ids.stop - 1}"

# Named pybullet_data objects (URDF path, scale that fits a ~10 cm gripper).
NAMED_OBJECTS: dict[str, tuple[str, float]] = {
    "duck": ("duck_vhacd.urdf", 0.8),
    "teddy": ("teddy_vhacd.urdf", 0.8),
    "lego": ("lego/lego.urdf", 1.0),
    "jenga": ("jenga/jenga.urdf", 1.0),
    "mug": ("objects/mug.urdf", 0.8),
    "domino": ("domino/domino.urdf", 1.0),
    "block": ("block.urdf", 1.0),
    "cube_small": ("cube_small.urdf", 1.0),
    "sphere_small": ("sphere_small.urdf", 1.0),
}

_RANGE = re.compile(r"^\s*(\d+)\s*(?:-\s*(\d+)\s*)?$")


class ReservedObjectError(ValueError):
    """A training / tuning run asked for objects reserved for evaluation."""


@dataclass(frozen=True)
class ObjectRef:
    """One catalogue object: ``key`` is a 3-digit random_urdfs id (``"042"``) or a named object."""

    key: str

    @property
    def is_named(self) -> bool:
        return self.key in NAMED_OBJECTS

    @property
    def urdf(self) -> str:
        """URDF path relative to ``pybullet_data``."""
        if self.is_named:
            return NAMED_OBJECTS[self.key][0]
        return f"random_urdfs/{self.key}/{self.key}.urdf"

    @property
    def path(self) -> Path:
        return Path(pybullet_data.getDataPath()) / self.urdf

    @property
    def reserved(self) -> bool:
        """Whether the object is kept apart for evaluation (never trained or tuned on)."""
        return self.is_named or int(self.key) in EVAL_IDS


def parse_objects(spec: str) -> list[ObjectRef]:
    """Parse ``"0-899"``, ``"900-999,5"``, ``"named"``, ``"duck,mug"``, a split's name (``"validation"``:
    :data:`OBJECT_SPLITS`) or mixtures into object refs."""
    refs: list[ObjectRef] = []
    for part in spec.split(","):
        part = part.strip()
        if not part:
            continue
        if part == "named":
            refs.extend(ObjectRef(k) for k in NAMED_OBJECTS)
            continue
        if part in NAMED_OBJECTS:
            refs.append(ObjectRef(part))
            continue
        if part in OBJECT_SPLITS:
            refs.extend(ObjectRef(f"{i:03d}") for i in OBJECT_SPLITS[part])
            continue
        m = _RANGE.match(part)
        if not m:
            raise ValueError(
                f"bad object spec {part!r}: use ids like 0-899, 900,901, a split ({', '.join(OBJECT_SPLITS)}) "
                f"or names {sorted(NAMED_OBJECTS)} or 'named'"
            )
        lo = int(m.group(1))
        hi = int(m.group(2)) if m.group(2) else lo
        if lo > hi or hi >= N_RANDOM_URDFS:
            raise ValueError(f"bad id range {part!r}: random_urdfs ids are 0-{N_RANDOM_URDFS - 1}")
        refs.extend(ObjectRef(f"{i:03d}") for i in range(lo, hi + 1))
    if not refs:
        raise ValueError(f"object spec {spec!r} names no objects")
    return list(dict.fromkeys(refs))


def check_training_objects(refs: list[ObjectRef]) -> None:
    """Raise :class:`ReservedObjectError` if any object is reserved for evaluation."""
    bad = [r.key for r in refs if r.reserved]
    if bad:
        shown = ", ".join(bad[:8]) + (" ..." if len(bad) > 8 else "")
        raise ReservedObjectError(
            f"{len(bad)} object(s) reserved for evaluation requested for training data: {shown}. "
            f"Train and tune on random_urdfs ids {TRAIN_IDS.start}-{TRAIN_IDS.stop - 1} only; ids "
            f"{EVAL_IDS.start}-{EVAL_IDS.stop - 1} and the named objects ({', '.join(NAMED_OBJECTS)}) "
            "are kept for independent evaluation."
        )
