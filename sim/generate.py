"""Generate a simulated, physics-labelled grasp dataset in Cornell's format (local processes or Ray, resumable).

Scene ``i`` of a run is drawn from ``SeedSequence([seed, i])`` alone, so the
dataset does not depend on the engine, the number of workers or on
interruptions; a rerun with the same settings skips every complete scene
(``cpos.txt`` is written last) and a rerun with more ``scenes`` extends the
dataset.  :func:`generate_scene` is the per-scene work of both engines
(:mod:`sim.engines`): it returns the scene's files as bytes, and the driver
writes them, so Ray workers need no shared file system.  Only
``random_urdfs`` ids 000-899 may be used (:func:`sim.objects.check_training_objects`).

Per scene ``pcdNNNNNN`` (``NNNNNN`` = 100000 + i): ``r.png``, ``d.tiff``,
``cpos.txt``, ``cneg.txt``, ``scene.json`` (the scene spec: reload it with
:meth:`sim.scene.SceneSpec.load`) and ``trials.json`` (every candidate and its
outcome).  A scene whose objects never come to rest in view (:class:`sim.scene.EmptySceneError`)
gets only ``skipped.json``, its reason: it counts as done, and the summary lists it.
``manifest.json`` holds the settings, ``summary.json`` the totals.
Scenes with tools (``tool_fraction > 0``) save a :class:`sim.spec.ToolSceneSpec`
(``ToolSceneSpec.load`` reads both kinds).  With ``model`` and ``n_model``, a grasp
net's own top ``n_model`` grasps on each view are executed too (on-policy labels:
:func:`sim.labels.model_candidates`); the manifest records the model's path only, so
keep the file unchanged while a run resumes.

Scenes of a setup family (``setup``, :mod:`sim.setups`) are rendered by their
own camera and written as the network sees them: the frame scaled by its cell's
calibrated metres per pixel to the networks' object scale and centre-cropped to
``image_size`` (:func:`grasp.framing.frame_to_input`, as the service frames a
camera's frame), the labels with it; ``trials.json`` stays in the camera's pixels
and ``framing.json`` holds the mapping (``grasp.framing.Framing``) and the frame's size.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from grasp.framing import frame_to_input
from sim.camera import frame_scale
from sim.defaults import CAMERA_HEIGHT_RANGE, DEFAULT_ANTIPODAL, DEFAULT_RANDOM, TRAIN_OBJECTS
from sim.engines import default_workers, imap_unordered
from sim.gripper import SIM_FINGERS, Fingers
from sim.labels import LABEL_JAW_PX, encode_cornell, label_scene, model_candidates, sample_stem, write_files
from sim.objects import check_training_objects, parse_objects
from sim.planners import OnnxModel
from sim.randomise import DrawOptions
from sim.scene import IMAGE_SIZE, PHYSICS_MODES, EmptySceneError, Observation, SceneSpec, make_scene
from sim.setups import TRAINING_SETUPS
from sim.tool_scenes import ToolWorld
from sim.tools import TOOL_CLASSES

MANIFEST = "manifest.json"
SUMMARY = "summary.json"
SKIPPED = "skipped.json"


@dataclass(frozen=True)
class GenerateConfig:
    """Settings of a generation run, recorded in the manifest; they must match on resume."""

    scenes: int
    min_objects: int = 1
    max_objects: int = 6
    objects: str = TRAIN_OBJECTS
    seed: int = 0
    physics: str = "randomised"
    randomise: bool = True
    n_antipodal: int = DEFAULT_ANTIPODAL
    n_random: int = DEFAULT_RANDOM
    image_size: int = IMAGE_SIZE
    jaw_px: float = LABEL_JAW_PX
    object_scale: tuple[float, float] = (1.0, 1.0)  # multiplier of every object's scale (log-uniform)
    camera_height: tuple[float, float] = CAMERA_HEIGHT_RANGE  # m, randomised scenes
    tool_fraction: float = 0.0  # probability that an object is a procedural tool (sim.tools)
    tool_classes: tuple[str, ...] = TOOL_CLASSES
    closed_gap: float = SIM_FINGERS.closed_gap  # m, the gap the fingers close to (sim.gripper.Fingers)
    tip_clearance: float = SIM_FINGERS.tip_clearance  # m, the fingertips' lowest height above the table
    model: str | None = None  # ONNX grasp model whose own grasps are executed too (on-policy labels)
    n_model: int = 0  # the model's top-ranked grasps executed per scene
    setup: str | None = None  # a setup family (sim.setups.TRAINING_SETUPS) instead of the nominal camera

    def fingers(self) -> Fingers:
        return Fingers(self.closed_gap, self.tip_clearance)

    def draw_options(self) -> DrawOptions:
        return DrawOptions(self.object_scale, self.camera_height, self.tool_fraction, self.tool_classes, self.setup)

    def validate(self) -> None:
        if self.scenes < 0:
            raise ValueError("scenes must be >= 0")
        if not 1 <= self.min_objects <= self.max_objects:
            raise ValueError(
                f"need 1 <= min_objects <= max_objects, got {self.min_objects}, {self.max_objects}"
            )
        if self.physics not in PHYSICS_MODES:
            raise ValueError(f"physics must be one of {PHYSICS_MODES}")
        if min(self.n_antipodal, self.n_random, self.n_model) < 0 or self.n_antipodal + self.n_random == 0:
            raise ValueError("need at least one candidate per object, and no negative counts")
        if bool(self.n_model) != bool(self.model):
            raise ValueError("model grasps need both a model and n_model >= 1")
        if self.model and not Path(self.model).is_file():
            raise ValueError(f"no model file {self.model}")
        self.draw_options().validate(self.randomise)
        if self.setup is not None and self.setup not in TRAINING_SETUPS:
            raise ValueError(f"setup {self.setup} is held out: training data may use only {', '.join(TRAINING_SETUPS)}")
        self.fingers().validate()
        check_training_objects(parse_objects(self.objects))

    def content(self) -> dict:
        """The settings that determine the generated files (everything recorded in the manifest), as JSON values."""
        return json.loads(json.dumps(asdict(self) | {"scenes": None}))


def _defaults() -> dict:
    """Every setting's default as a JSON value: what a manifest written before the setting existed meant."""
    return json.loads(json.dumps({f.name: f.default for f in fields(GenerateConfig) if f.name != "scenes"}))


def scene_seeds(seed: int, index: int) -> tuple[int, int, int]:
    """Seeds of scene ``index``: (scene drawing, object count, labelling)."""
    a, b, c = np.random.SeedSequence([seed, index]).generate_state(3)
    return int(a), int(b), int(c)


@dataclass
class SceneFiles:
    """One generated scene: its files (name -> bytes, in writing order, ``cpos.txt`` last) and statistics."""

    index: int
    files: dict[str, bytes]
    stats: dict


_WORLD: ToolWorld | None = None
_MODELS: dict[tuple[str, int], OnnxModel] = {}


def _world() -> ToolWorld:
    """This process's pybullet world (one per worker process, reused for every scene it makes)."""
    global _WORLD
    if _WORLD is None:
        _WORLD = ToolWorld()
    return _WORLD


def _model(path: str, top_k: int) -> OnnxModel:
    """This process's session of ``path`` (one per worker process, one thread)."""
    if (path, top_k) not in _MODELS:
        _MODELS[path, top_k] = OnnxModel(path, top_k=top_k)
    return _MODELS[path, top_k]


def _proposer(cfg: GenerateConfig, jaw_px: float):
    """The model's candidates for a view, or None without a model."""
    if not cfg.model:
        return None
    model = _model(cfg.model, cfg.n_model)
    return lambda obs: model_candidates(
        obs, model.predict(obs.rgb, obs.calibration).rects, model.opening_scale, jaw_px
    )


def jaw_for(cfg: GenerateConfig, spec: SceneSpec) -> float:
    """The labels' jaw size in the camera's pixels: ``cfg.jaw_px`` as the network sees it (a setup scene's
    frame is scaled by its calibration; the jaw size is not executed, only regressed)."""
    calibration = spec.camera.calibration
    return cfg.jaw_px if calibration is None else cfg.jaw_px / frame_scale(metres_per_pixel=calibration)


def generate_scene(index: int, cfg: GenerateConfig) -> SceneFiles:
    """Draw, label and encode scene ``index``: the per-scene work of every engine (depends on ``cfg`` and
    ``index`` only)."""
    t0, c0 = time.perf_counter(), time.process_time()
    world = _world()
    refs = parse_objects(cfg.objects)
    s_scene, s_count, s_label = scene_seeds(cfg.seed, index)
    n = int(np.random.default_rng(s_count).integers(cfg.min_objects, cfg.max_objects + 1))
    stem = sample_stem(index)
    stats = {"index": index, "objects": 0, "trials": 0, "positives": 0, "skipped": False}
    try:
        spec = make_scene(world, s_scene, refs, n, cfg.physics, cfg.randomise, cfg.image_size, cfg.draw_options())
    except EmptySceneError as e:
        cost = {"seconds": time.perf_counter() - t0, "cpu_seconds": time.process_time() - c0}
        return SceneFiles(index, {f"{stem}{SKIPPED}": json.dumps({"reason": str(e)}).encode()},
                          stats | cost | {"skipped": True})
    jaw_px = jaw_for(cfg, spec)
    labelled = label_scene(
        world, spec, np.random.default_rng(s_label), cfg.n_antipodal, cfg.n_random, jaw_px, cfg.fingers(),
        _proposer(cfg, jaw_px),
    )
    trials = [
        {"kind": c.kind, "target": c.target, "rect": [float(v) for v in c.rect], **r.to_dict()}
        for c, r in zip(labelled.candidates, labelled.results, strict=True)
    ]
    obs = labelled.observation
    files = {f"{stem}scene.json": spec.to_json().encode(), f"{stem}trials.json": json.dumps(trials).encode()}
    if obs.calibration is None:
        files |= encode_cornell(stem, obs.rgb, obs.depth, labelled.positives, labelled.negatives)
    else:
        files |= net_view(stem, obs, labelled.positives, labelled.negatives, cfg.image_size)
    stats |= {
        "objects": len(spec.objects),
        "trials": len(trials),
        "positives": len(labelled.positives),
        "seconds": time.perf_counter() - t0,
        "cpu_seconds": time.process_time() - c0,
    }
    return SceneFiles(index, files, stats)


def net_view(stem: str, obs: Observation, positives: np.ndarray, negatives: np.ndarray, size: int) -> dict[str, bytes]:
    """A setup scene's sample as the network sees it: ``framing.json`` and :func:`encode_cornell`'s files.

    Rectangles whose centre leaves the crop are dropped.
    """
    rgb, framing = frame_to_input(obs.rgb, size, frame_scale(metres_per_pixel=obs.calibration))
    m = np.array([[framing.scale, 0.0, framing.offset_x], [0.0, framing.scale, framing.offset_y]])
    depth = cv2.warpAffine(obs.depth, m, (size, size), flags=cv2.INTER_NEAREST, borderValue=0.0)

    def inside(rects: np.ndarray) -> np.ndarray:
        r = framing.to_net(rects)
        return r[np.all((r[:, :2] >= 0) & (r[:, :2] < size), axis=1)]

    record = asdict(framing) | {"frame_size": [int(obs.rgb.shape[1]), int(obs.rgb.shape[0])]}
    return {f"{stem}framing.json": json.dumps(record).encode(),
            **encode_cornell(stem, rgb, depth, inside(positives), inside(negatives))}


def _task(args: tuple[int, GenerateConfig]) -> SceneFiles:
    return generate_scene(*args)


def is_done(out: Path, index: int) -> bool:
    stem = out / sample_stem(index)
    return Path(f"{stem}cpos.txt").exists() or Path(f"{stem}{SKIPPED}").exists()


def check_manifest(out: Path, cfg: GenerateConfig) -> None:
    """Write the manifest, or check that an existing one matches ``cfg`` (resume / extend)."""
    path = out / MANIFEST
    if path.exists():
        old = _defaults() | json.loads(path.read_text())
        diff = {k: (old.get(k), v) for k, v in cfg.content().items() if old.get(k) != v}
        if diff:
            raise ValueError(f"{out} was generated with other settings {diff} (old, new); use another --out")
    else:
        path.write_text(json.dumps(cfg.content(), indent=1))


def generate(
    cfg: GenerateConfig,
    out: str | Path,
    workers: int | None = None,
    progress: bool = True,
    engine: str = "local",
    ray_address: str | None = None,
) -> dict:
    """Generate (or resume) a dataset under ``out``; returns the summary (also written to summary.json).

    ``engine`` and ``workers`` choose where :func:`generate_scene` runs (:func:`sim.engines.imap_unordered`:
    ``local`` processes, default one per CPU, or Ray tasks); the files are the same for every choice.
    """
    cfg.validate()
    if workers is not None and workers < 1:
        raise ValueError(f"workers must be at least 1, got {workers}")
    if engine == "local" and workers is None:
        workers = default_workers()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    check_manifest(out, cfg)
    todo = [i for i in range(cfg.scenes) if not is_done(out, i)]
    stats: list[dict] = []
    t0 = time.perf_counter()
    with tqdm(
        total=cfg.scenes,
        initial=cfg.scenes - len(todo),
        unit="scene",
        disable=not progress,
        desc=f"sim generate ({engine})",
    ) as bar:
        for scene in imap_unordered(_task, [(i, cfg) for i in todo], engine, workers, ray_address):
            write_files(out, scene.files)
            stats.append(scene.stats)
            trials = sum(x["trials"] for x in stats)
            bar.update(1)
            bar.set_postfix(
                trials_per_s=f"{trials / (time.perf_counter() - t0):.1f}",
                positive=f"{sum(x['positives'] for x in stats) / max(trials, 1):.2f}",
                skipped=sum(x["skipped"] for x in stats),
            )
    wall = time.perf_counter() - t0
    summary = summarise(out, cfg)
    if stats:
        trials = sum(s["trials"] for s in stats)
        summary["this_run"] = {
            "scenes": len(stats),
            "trials": trials,
            "wall_seconds": wall,
            "trials_per_second": trials / wall if wall > 0 else None,
            "cpu_seconds_per_trial": sum(s["cpu_seconds"] for s in stats) / max(trials, 1),
            "engine": engine,
            "workers": workers,  # ray: None = as many as the cluster's CPUs
        }
    (out / SUMMARY).write_text(json.dumps(summary, indent=1))
    return summary


def summarise(out: Path, cfg: GenerateConfig) -> dict:
    """Totals over every complete scene under ``out``, and the indices of the skipped ones."""
    scenes = trials = positives = objects = 0
    by_kind: dict[str, list[int]] = {}
    skipped = [i for i in range(cfg.scenes) if (out / f"{sample_stem(i)}{SKIPPED}").exists()]
    for i in range(cfg.scenes):
        path = out / f"{sample_stem(i)}trials.json"
        if not is_done(out, i) or not path.exists():
            continue
        scenes += 1
        rows = json.loads(path.read_text())
        objects += len({r["target"] for r in rows})
        trials += len(rows)
        positives += sum(r["success"] for r in rows)
        for r in rows:
            by_kind.setdefault(r["kind"], [0, 0])
            by_kind[r["kind"]][0] += 1
            by_kind[r["kind"]][1] += int(r["success"])
    return {
        "scenes": scenes,
        "labelled_objects": objects,
        "trials": trials,
        "positives": positives,
        "negatives": trials - positives,
        "success_rate_by_kind": {k: s / n for k, (n, s) in by_kind.items() if n},
        "skipped_scenes": skipped,
        "config": cfg.content() | {"scenes": cfg.scenes},
    }
