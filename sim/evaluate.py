"""Grasp success measured by execution: single-object success rate and clutter clearance rate.

Every planner (a model and the two mask baselines, :mod:`sim.planners`) sees
the same scenes.  Single-object scenes: one attempt each, success = the object
is lifted, held through the shake.  Clutter scenes: pick until the table is
empty, at most ``2 x`` the object count attempts; after each attempt the
lifted objects leave, the rest settle (objects pushed off the table or out of
view count as lost, not cleared); clearance rate = objects picked / objects.

Writes ``results.json`` (rates, failure reasons, every attempt) and contact
sheets per planner and setting (``sheet_<planner>_<single|clutter>.png``: each
attempt's view with its rectangle, framed green for success and red for
failure, labelled ``s<scene>`` or ``c<scene>.<attempt>``).
"""

from __future__ import annotations

import json
import time
from collections import Counter
from dataclasses import asdict, dataclass, field
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from grasp.geometry import to_corners
from sim.defaults import EVAL_OBJECTS, RESULTS
from sim.objects import VALIDATION_OBJECTS, parse_objects
from sim.planners import Planner
from sim.randomise import DrawOptions
from sim.scene import IMAGE_SIZE, PHYSICS_MODES, SceneSpec, World, make_scene
from sim.trial import execute, scene_layout

SHEET_COLUMNS = 8
SHEET_TILE = 168
SHEET_BORDER = 5
SHEET_MAX_TILES = 96
SUCCESS_BGR = (60, 200, 60)
FAILURE_BGR = (40, 40, 230)
OPENING_BGR = (255, 255, 255)
JAW_BGR = (0, 200, 255)
CLUTTER_FACTOR = 2  # at most this many attempts per object in a clutter scene
SINGLE, CLUTTER = 0, 1


@dataclass(frozen=True)
class EvaluateConfig:
    """Which scenes to evaluate on (object ids default to the held-out 900-999)."""

    single_scenes: int = 50
    clutter_scenes: int = 10
    min_objects: int = 3
    max_objects: int = 6
    objects: str = EVAL_OBJECTS
    seed: int = 0
    physics: str = "randomised"
    randomise: bool = True
    image_size: int = IMAGE_SIZE
    object_scale: tuple[float, float] = (1.0, 1.0)  # multiplier of every object's scale (log-uniform)
    setup: str | None = None  # a setup family (sim.setups) instead of the nominal camera

    def validate(self) -> None:
        if self.physics not in PHYSICS_MODES:
            raise ValueError(f"physics must be one of {PHYSICS_MODES}")
        if not 1 <= self.min_objects <= self.max_objects:
            raise ValueError("need 1 <= min_objects <= max_objects")
        parse_objects(self.objects)
        self.draw_options().validate(self.randomise)

    def draw_options(self) -> DrawOptions:
        return DrawOptions(object_scale=tuple(self.object_scale), setup=self.setup)


@dataclass
class Attempt:
    """One executed (or impossible) grasp of a planner."""

    planner: str
    setting: str  # "single" or "clutter"
    scene: int
    attempt: int
    objects_left: int
    rect: list[float] | None
    success: bool
    reason: str
    lifted: list[int] = field(default_factory=list)
    descent_contact: bool = False


def eval_scenes(world: World, cfg: EvaluateConfig) -> tuple[list[SceneSpec], list[SceneSpec]]:
    """The single-object and clutter scenes of an evaluation (deterministic in ``cfg.seed``)."""
    refs = parse_objects(cfg.objects)
    single, clutter = [], []
    for i in range(cfg.single_scenes):
        seed = int(np.random.SeedSequence([cfg.seed, SINGLE, i]).generate_state(1)[0])
        single.append(make_scene(world, seed, refs, 1, cfg.physics, cfg.randomise, cfg.image_size,
                                 cfg.draw_options()))
    for i in range(cfg.clutter_scenes):
        ss = np.random.SeedSequence([cfg.seed, CLUTTER, i])
        seed, count = (int(v) for v in ss.generate_state(2))
        n = int(np.random.default_rng(count).integers(cfg.min_objects, cfg.max_objects + 1))
        clutter.append(make_scene(world, seed, refs, n, cfg.physics, cfg.randomise, cfg.image_size,
                                  cfg.draw_options()))
    return single, clutter


def _draw(rgb: np.ndarray, rect: np.ndarray | None, success: bool) -> np.ndarray:
    """A contact-sheet tile (BGR): the view, the rectangle (opening edges white, jaws orange), a border."""
    img = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
    img = cv2.resize(img, (SHEET_TILE - 2 * SHEET_BORDER,) * 2, interpolation=cv2.INTER_LINEAR)
    if rect is not None:
        s = img.shape[1] / rgb.shape[1]
        c = np.round((to_corners(rect)[0] * s - 0.5) * 16).astype(np.int32)
        for a, b, col in ((0, 1, OPENING_BGR), (2, 3, OPENING_BGR), (1, 2, JAW_BGR), (3, 0, JAW_BGR)):
            cv2.line(img, tuple(c[a]), tuple(c[b]), col, 2, cv2.LINE_AA, shift=4)
    return cv2.copyMakeBorder(
        img, *(SHEET_BORDER,) * 4, cv2.BORDER_CONSTANT, value=SUCCESS_BGR if success else FAILURE_BGR
    )


def _label(tile: np.ndarray, text: str) -> np.ndarray:
    cv2.putText(
        tile,
        text,
        (SHEET_BORDER + 3, SHEET_TILE - SHEET_BORDER - 5),
        cv2.FONT_HERSHEY_SIMPLEX,
        0.4,
        (255, 255, 255),
        1,
        cv2.LINE_AA,
    )
    return tile


def contact_sheet(tiles: list[np.ndarray], path: Path) -> None:
    """Write tiles (each SHEET_TILE square, BGR) as a grid PNG."""
    tiles = tiles[:SHEET_MAX_TILES] or [np.zeros((SHEET_TILE, SHEET_TILE, 3), np.uint8)]
    rows = []
    for r in range(0, len(tiles), SHEET_COLUMNS):
        row = tiles[r : r + SHEET_COLUMNS]
        row += [np.zeros_like(tiles[0])] * (SHEET_COLUMNS - len(row))
        rows.append(np.concatenate(row, axis=1))
    cv2.imwrite(str(path), np.concatenate(rows, axis=0))


def _attempt(
    world: World,
    spec: SceneSpec,
    planner: Planner,
    rng: np.random.Generator,
    noise_key: int,
    setting: str,
    scene: int,
    attempt: int,
) -> tuple[Attempt, np.ndarray]:
    world.build(spec)
    obs = world.render(noise_key)
    rect = planner.plan(obs, rng)
    if rect is None:
        return Attempt(
            planner.name, setting, scene, attempt, len(spec.objects), None, False, "no_grasp"
        ), _draw(obs.rgb, None, False)
    layout = scene_layout(world, spec) if len(spec.objects) > 1 else None
    result = execute(world, spec, obs.plan(rect), None, layout)
    a = Attempt(
        planner.name,
        setting,
        scene,
        attempt,
        len(spec.objects),
        [float(v) for v in rect],
        result.success,
        result.reason,
        result.lifted,
        result.descent_contact,
    )
    return a, _draw(obs.rgb, rect, result.success)


def _after(world: World, spec: SceneSpec, lifted: list[int]) -> tuple[SceneSpec, int]:
    """The scene after an attempt (``world`` holds its end state): lifted objects gone, the rest settled.

    Returns the new spec and how many objects were lost (off the table or out of view).
    """
    remaining = world.current_spec().without(lifted)
    world.build(remaining, textures=False)
    world.settle()
    keep = set(world.objects_in_view())
    settled = world.current_spec()
    new = settled.without([o.index for o in settled.objects if o.index not in keep])
    return new, len(remaining.objects) - len(new.objects)


def run_evaluation(
    cfg: EvaluateConfig,
    planners: list[Planner],
    out: str | Path,
    progress: bool = True,
    extra: dict | None = None,
) -> dict:
    """Evaluate ``planners`` on the scenes of ``cfg``; writes results.json and contact sheets to ``out``."""
    cfg.validate()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    attempts: list[Attempt] = []
    tiles: dict[tuple[str, str], list[np.ndarray]] = {}
    clearance: dict[str, dict] = {
        p.name: {"objects": 0, "picked": 0, "lost": 0, "attempts": 0} for p in planners
    }
    seconds: dict[str, float] = {p.name: 0.0 for p in planners}
    with World() as world:
        single, clutter = eval_scenes(world, cfg)
        total = len(planners) * (len(single) + len(clutter))
        with tqdm(total=total, unit="scene", desc="sim evaluate", disable=not progress) as bar:
            for k, planner in enumerate(planners):
                t0 = time.perf_counter()
                for i, spec in enumerate(single):
                    rng = np.random.default_rng([cfg.seed, SINGLE, i, k])
                    a, tile = _attempt(world, spec, planner, rng, 0, "single", i, 0)
                    attempts.append(a)
                    tiles.setdefault((planner.name, "single"), []).append(_label(tile, f"s{i}"))
                    bar.update(1)
                for i, spec in enumerate(clutter):
                    c = clearance[planner.name]
                    c["objects"] += len(spec.objects)
                    state = spec
                    for j in range(CLUTTER_FACTOR * len(spec.objects)):
                        if not state.objects:
                            break
                        rng = np.random.default_rng([cfg.seed, CLUTTER, i, j, k])
                        a, tile = _attempt(world, state, planner, rng, j, "clutter", i, j)
                        attempts.append(a)
                        tiles.setdefault((planner.name, "clutter"), []).append(_label(tile, f"c{i}.{j}"))
                        c["attempts"] += 1
                        if a.rect is not None:
                            state, lost = _after(world, state, a.lifted if a.success else [])
                            c["picked"] += len(a.lifted) if a.success else 0
                            c["lost"] += lost
                    bar.update(1)
                seconds[planner.name] = time.perf_counter() - t0
    results = summarise(attempts, clearance, seconds)
    results["config"] = asdict(cfg)
    results["attempts"] = [asdict(a) for a in attempts]
    if extra:
        results.update(extra)
    (out / RESULTS).write_text(json.dumps(results, indent=1))
    for (name, setting), ts in tiles.items():
        contact_sheet(ts, out / f"sheet_{name}_{setting}.png")
    return results


def validation_sweep(planners: list[Planner], out: str | Path, seed: int, single: int = 120,
                     clutter: int = 30) -> dict[str, dict[str, float]]:
    """Each planner's top grasp on the same validation scenes (objects 800-899, where recipes are chosen):
    ``{planner name: {"single": success rate, "clutter_attempts": attempt success rate}}``."""
    cfg = EvaluateConfig(single_scenes=single, clutter_scenes=clutter, objects=VALIDATION_OBJECTS, seed=seed)
    res = run_evaluation(cfg, planners, out)
    return {p.name: {"single": res["single"][p.name]["success_rate"],
                     "clutter_attempts": res["clutter"][p.name]["attempt_success_rate"]} for p in planners}


def summarise(attempts: list[Attempt], clearance: dict[str, dict], seconds: dict[str, float]) -> dict:
    """Per planner: single-object success rate, clutter clearance and per-attempt success, failure reasons."""
    out: dict[str, dict] = {"single": {}, "clutter": {}}
    for name in clearance:
        s = [a for a in attempts if a.planner == name and a.setting == "single"]
        c = [a for a in attempts if a.planner == name and a.setting == "clutter"]
        out["single"][name] = {
            "attempts": len(s),
            "successes": sum(a.success for a in s),
            "success_rate": sum(a.success for a in s) / len(s) if s else None,
            "failures": dict(Counter(a.reason for a in s if not a.success)),
        }
        cl = clearance[name]
        out["clutter"][name] = {
            **cl,
            "clearance_rate": cl["picked"] / cl["objects"] if cl["objects"] else None,
            "attempt_success_rate": sum(a.success for a in c) / len(c) if c else None,
            "failures": dict(Counter(a.reason for a in c if not a.success)),
            "failures_with_descent_contact": sum(a.descent_contact for a in c if not a.success),
        }
        out.setdefault("seconds", {})[name] = seconds[name]
    return out
