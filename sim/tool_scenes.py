"""Scenes of hand tools among distractor objects, rendered top-down, with class labels and boxes.

A :class:`ToolSceneSpec` (defined in :mod:`sim.spec`, re-exported here) is a
:class:`sim.spec.SceneSpec` whose objects are either ``random_urdfs``
distractors (ids 000-899 only) or tools: a tool's ``ObjectSpec.key`` is
``"tool:<k>"`` and ``spec.tools["tool:<k>"]`` holds its
:class:`sim.tools.ToolShape`.  :class:`ToolWorld` (a :class:`sim.scene.World`)
builds both, so everything of ``sim`` that takes a world (rendering, grasp
trials, settling) works on tool scenes unchanged.

Labels come from the noise-free segmentation: per visible object, its class
(a tool class or ``None`` for a distractor) and its box ``(x0, y0, x1, y1)``
in pixels (edge convention: ``x1`` is one past the last column).

Datasets: scene ``i`` of a split is drawn from ``SeedSequence([split_base + i])``;
``train`` seeds start at 0, ``heldout`` at :data:`HELDOUT_SEED_BASE`, so the
two never share a scene.  Per scene, ``images/NNNNNNN.png`` and
``labels/NNNNNNN.json`` (objects with classes and boxes, plus the scene spec).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from grasp.data.tool_scenes import IMAGES, LABELS, MANIFEST, ToolDataset, ToolSample
from sim.objects import TRAIN_IDS, ObjectRef, check_training_objects, parse_objects
from sim.randomise import FLIP_PROBABILITY, draw_scene, flat_quaternion
from sim.scene import Observation, World
from sim.spec import TOOL_KEY_PREFIX, ObjectSpec, SceneSpec, ToolSceneSpec, is_tool
from sim.tools import TOOL_CLASSES, ToolShape, build_tool, draw_tool

__all__ = [
    "FLIP_PROBABILITY",
    "IMAGES",
    "LABELS",
    "MANIFEST",
    "ToolDataset",
    "ToolSample",
    "ToolSceneConfig",
    "ToolSceneSpec",
    "ToolWorld",
    "is_tool",
    "make_tool_scene",
    "render_tool_scene",
    "write_dataset",
]

TOOL_IMAGE_SIZE = 256
TRAIN_SEED_BASE = 0
HELDOUT_SEED_BASE = 10_000_000
SPLITS = {"train": TRAIN_SEED_BASE, "heldout": HELDOUT_SEED_BASE}
TOOLS_RANGE = (1, 4)  # tools per scene (inclusive)
DISTRACTORS_RANGE = (0, 3)
SPREAD = 0.09  # m: objects are dropped within +-SPREAD of the table centre
DROP_HEIGHT = 0.03
DROP_SPACING = 0.03
TOOL_MASS_RANGE = (0.1, 0.4)  # kg
MIN_BOX_PIXELS = 40  # visible pixels an object needs to be labelled
MAX_TRIES = 5


class ToolWorld(World):
    """A :class:`sim.scene.World` that also builds the tools of a :class:`ToolSceneSpec`."""

    def build(self, spec: SceneSpec, textures: bool = True, fixed: set[int] | frozenset[int] = frozenset()) -> None:
        tools = [o for o in spec.objects if is_tool(o)]
        super().build(replace(spec, objects=[o for o in spec.objects if not is_tool(o)]), textures, fixed)
        shapes = getattr(spec, "tools", {})
        for o in tools:
            self.object_uids[o.index] = build_tool(
                self.p, shapes[o.key].scaled(o.scale), o.position, o.orientation, o.mass, o.friction,
                static=o.index in fixed,
            )
        self.object_uids = dict(sorted(self.object_uids.items()))
        self.spec = spec


@dataclass(frozen=True)
class ToolSceneConfig:
    """How tool scenes are drawn (distractors from ``objects``, ids 000-899 only)."""

    tools: tuple[int, int] = TOOLS_RANGE
    distractors: tuple[int, int] = DISTRACTORS_RANGE
    classes: tuple[str, ...] = TOOL_CLASSES
    objects: str = f"{TRAIN_IDS.start}-{TRAIN_IDS.stop - 1}"
    physics: str = "randomised"
    image_size: int = TOOL_IMAGE_SIZE

    def refs(self) -> list[ObjectRef]:
        refs = parse_objects(self.objects)
        check_training_objects(refs)
        return refs


def draw_tool_scene(
    rng: np.random.Generator, cfg: ToolSceneConfig, refs: list[ObjectRef], seed: int = 0
) -> ToolSceneSpec:
    """An unsettled tool scene: tools and distractors above the table, randomised appearance and camera."""
    n_tools = int(rng.integers(cfg.tools[0], cfg.tools[1] + 1))
    n_dist = int(rng.integers(cfg.distractors[0], cfg.distractors[1] + 1))
    base = draw_scene(rng, refs, max(n_dist, 1), cfg.physics, True, cfg.image_size, seed)
    distractors = base.objects[:n_dist]
    objects: list[ObjectSpec] = []
    tools: dict[str, ToolShape] = {}
    order = rng.permutation(n_tools + n_dist)
    for slot, j in enumerate(order):
        xy = rng.uniform(-SPREAD, SPREAD, size=2)
        z = DROP_HEIGHT + DROP_SPACING * slot
        if j < n_tools:
            key = f"{TOOL_KEY_PREFIX}{j}"
            tools[key] = draw_tool(rng, cfg.classes[int(rng.integers(len(cfg.classes)))])
            mass = float(rng.uniform(*TOOL_MASS_RANGE))
            friction = distractors[0].friction if distractors else float(rng.uniform(0.4, 0.8))
            objects.append(
                ObjectSpec(
                    slot,
                    key,
                    1.0,
                    (float(xy[0]), float(xy[1]), z),
                    flat_quaternion(rng),
                    tools[key].parts[0].color,
                    mass,
                    friction,
                )
            )
        else:
            d = distractors[j - n_tools]
            objects.append(replace(d, index=slot, position=(float(xy[0]), float(xy[1]), z)))
    objects.sort(key=lambda o: o.index)
    fields = {f: getattr(base, f) for f in base.__dataclass_fields__}
    fields["objects"] = objects
    return ToolSceneSpec(**fields, tools=tools)


def make_tool_scene(world: ToolWorld, seed: int, cfg: ToolSceneConfig | None = None) -> ToolSceneSpec:
    """Draw, drop and settle a tool scene; keep the objects at rest in view (re-indexed from 0).

    Retries (with the same seeded generator) until at least one tool is in view.
    """
    cfg = cfg or ToolSceneConfig()
    refs = cfg.refs()
    rng = np.random.default_rng(seed)
    for _ in range(MAX_TRIES):
        spec = draw_tool_scene(rng, cfg, refs, seed)
        world.build(spec, textures=False)
        world.settle()
        keep = set(world.objects_in_view())
        settled = world.current_spec()
        objs = [replace(o, index=j) for j, o in enumerate(x for x in settled.objects if x.index in keep)]
        if any(is_tool(o) for o in objs):
            return replace(settled, objects=objs)  # type: ignore[return-value]
    raise RuntimeError(f"tool scene seed {seed}: no tool came to rest in view after {MAX_TRIES} draws")


@dataclass(frozen=True)
class Label:
    """One visible object: scene ``index``, ``cls`` (None for a distractor), ``box`` (x0, y0, x1, y1) px."""

    index: int
    cls: str | None
    box: tuple[float, float, float, float]
    pixels: int

    def to_dict(self) -> dict:
        return {"index": self.index, "cls": self.cls, "box": list(self.box), "pixels": self.pixels}


def labels_from_mask(spec: ToolSceneSpec, mask: np.ndarray, min_pixels: int = MIN_BOX_PIXELS) -> list[Label]:
    """Class and box of every object with at least ``min_pixels`` visible pixels in ``mask`` (H, W)."""
    out = []
    for o in spec.objects:
        ys, xs = np.nonzero(mask == o.index + 1)
        if xs.size < min_pixels:
            continue
        box = (float(xs.min()), float(ys.min()), float(xs.max() + 1), float(ys.max() + 1))
        out.append(Label(o.index, spec.class_of(o.index), box, int(xs.size)))
    return out


def render_tool_scene(world: ToolWorld, spec: ToolSceneSpec, noise_key: int = 0) -> tuple[Observation, list[Label]]:
    """Build and render ``spec``; labels from the noise-free segmentation."""
    world.build(spec)
    obs = world.render(noise_key)
    return obs, labels_from_mask(spec, obs.mask)


def scene_seed(split: str, i: int) -> int:
    """The seed of scene ``i`` of a split (``train`` or ``heldout``)."""
    if split not in SPLITS:
        raise ValueError(f"split must be one of {sorted(SPLITS)}, got {split!r}")
    return int(np.random.SeedSequence([SPLITS[split] + i]).generate_state(1)[0])


def write_dataset(
    out: str | Path,
    split: str,
    scenes: int,
    cfg: ToolSceneConfig | None = None,
    start: int = 0,
    progress: bool = True,
) -> Path:
    """Render scenes ``start .. start + scenes - 1`` of ``split`` to ``out/<split>``; resumable (skips done)."""
    cfg = cfg or ToolSceneConfig()
    root = Path(out) / split
    (root / IMAGES).mkdir(parents=True, exist_ok=True)
    (root / LABELS).mkdir(parents=True, exist_ok=True)
    manifest = {"split": split, "config": {k: getattr(cfg, k) for k in cfg.__dataclass_fields__}}
    manifest["config"]["classes"] = list(cfg.classes)
    (root / MANIFEST).write_text(json.dumps(manifest, indent=1, default=list))
    with ToolWorld() as world:
        for i in tqdm(range(start, start + scenes), desc=f"tool scenes {split}", disable=not progress):
            name = f"{i:07d}"
            label_path = root / LABELS / f"{name}.json"
            if label_path.exists():
                continue
            seed = scene_seed(split, i)
            spec = make_tool_scene(world, seed, cfg)
            obs, labels = render_tool_scene(world, spec)
            cv2.imwrite(str(root / IMAGES / f"{name}.png"), cv2.cvtColor(obs.rgb, cv2.COLOR_RGB2BGR))
            record = {"seed": seed, "objects": [lb.to_dict() for lb in labels], "scene": spec.to_dict()}
            tmp = label_path.with_suffix(".tmp")
            tmp.write_text(json.dumps(record))
            tmp.replace(label_path)  # written last: a scene with a label file is complete
    return root


def main(argv: list[str] | None = None) -> None:
    """``python -m sim.tool_scenes OUT --split train --scenes 1200``: write a tool-scene dataset."""
    import argparse

    ap = argparse.ArgumentParser(description=main.__doc__)
    ap.add_argument("out", type=Path)
    ap.add_argument("--split", choices=sorted(SPLITS), default="train")
    ap.add_argument("--scenes", type=int, default=100)
    ap.add_argument("--start", type=int, default=0)
    ap.add_argument("--image-size", type=int, default=TOOL_IMAGE_SIZE)
    args = ap.parse_args(argv)
    root = write_dataset(args.out, args.split, args.scenes, ToolSceneConfig(image_size=args.image_size), args.start)
    print(root)


if __name__ == "__main__":
    main()
