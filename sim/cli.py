"""Command line: ``python -m sim generate|evaluate|calibrate`` (mounted by the main CLI as ``grasp sim ...``).

``add_subcommands(subparsers)`` registers both on any argparse subparsers
object; each sets ``func`` to a callable taking the parsed namespace and
returning an exit code.  Building the parser imports nothing heavy: pybullet
(which prints its build time to stdout on import) loads only when a command runs.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from sim.defaults import (
    CAMERA_HEIGHT_RANGE,
    DEFAULT_ANTIPODAL,
    DEFAULT_RANDOM,
    ENGINES,
    EVAL_OBJECTS,
    TRAIN_OBJECTS,
)
from sim.physics import PHYSICS_MODES
from sim.setups import SETUPS, TRAINING_SETUPS

if TYPE_CHECKING:
    from sim.evaluate import EvaluateConfig


def positive_int(text: str) -> int:
    """argparse type: an integer >= 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def float_range(text: str) -> tuple[float, float]:
    """argparse type: ``LO-HI`` (or one value ``X`` for ``X-X``) of non-negative numbers."""
    parts = text.split("-")
    try:
        lo, hi = (float(parts[0]), float(parts[-1])) if len(parts) in (1, 2) else (None, None)
    except ValueError:
        lo = hi = None
    if lo is None or hi is None or lo > hi:
        raise argparse.ArgumentTypeError(f"{text!r} is not a range LO-HI with LO <= HI, e.g. 0.5-2.0")
    return lo, hi


def fraction(text: str) -> float:
    """argparse type: a number within 0-1."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"must be within 0-1, got {value}")
    return value


def _add_scene_options(p: argparse.ArgumentParser, objects: str) -> None:
    p.add_argument(
        "--objects",
        default=objects,
        help=f"random_urdfs ids / ranges, splits by name (sim.objects.OBJECT_SPLITS: training, validation, "
        f"held-out, ...) and named objects, e.g. 0-899, validation, named (default {objects})",
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--physics",
        choices=PHYSICS_MODES,
        default="randomised",
        help="lenient: 0.1 kg, friction 1; randomised: mass and friction drawn per object",
    )
    p.add_argument(
        "--no-randomise", action="store_true", help="fixed colours, light, camera and no sensor noise"
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument(
        "--setup",
        choices=sorted(SETUPS),
        default=None,
        help="a setup family (sim.setups; docs/SIM.md): its cameras, lights, object sizes and friction instead "
        "of the nominal camera's, its frames framed by their cell's calibration; generate accepts "
        f"{', '.join(TRAINING_SETUPS)} only",
    )


def _add_object_scale(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--object-scale",
        type=float_range,
        default=(1.0, 1.0),
        metavar="LO-HI",
        help="multiplier of every object's scale, log-uniform per object, e.g. 0.5-2.0 (default 1: "
        "random_urdfs x0.55-0.8, named objects and tools their own size)",
    )


def _add_evaluation_scenes(p: argparse.ArgumentParser, single: int, clutter: int, out_help: str) -> None:
    """The scene options of ``evaluate`` and ``calibrate`` (read back by ``_evaluate_config``)."""
    p.add_argument("--single", type=int, default=single, help="single-object scenes")
    p.add_argument("--clutter", type=int, default=clutter, help="clutter scenes")
    p.add_argument("--min-objects", type=int, default=3)
    p.add_argument("--max-objects", type=int, default=6)
    p.add_argument("--out", required=True, type=Path, help=out_help)
    _add_object_scale(p)
    _add_scene_options(p, EVAL_OBJECTS)


def add_subcommands(subparsers: argparse._SubParsersAction) -> None:
    """Register ``generate``, ``evaluate`` and ``calibrate`` on an argparse subparsers object."""
    g = subparsers.add_parser(
        "generate",
        help="generate a physics-labelled dataset in Cornell's format",
        description="Simulated scenes labelled by executing candidate grasps (resumable).",
    )
    g.add_argument("--out", required=True, type=Path, help="output folder (rerun to resume or extend)")
    g.add_argument("--scenes", type=int, required=True, help="number of scenes (indices 0..N-1)")
    g.add_argument("--min-objects", type=int, default=1)
    g.add_argument("--max-objects", type=int, default=6)
    g.add_argument("--antipodal", type=int, default=DEFAULT_ANTIPODAL, help="antipodal candidates per object")
    g.add_argument("--random", type=int, default=DEFAULT_RANDOM, help="random candidates per object")
    g.add_argument("--model", type=Path, default=None,
                   help="ONNX grasp model: its own top --model-grasps grasps of each view are executed too")
    g.add_argument("--model-grasps", type=int, default=0, metavar="N",
                   help="the model's top-ranked grasps per scene (with --model; default 0)")
    _add_object_scale(g)
    g.add_argument(
        "--camera-height",
        type=float_range,
        default=CAMERA_HEIGHT_RANGE,
        metavar="LO-HI",
        help="camera height above the table in metres, uniform, within 0.3-1.2 (default "
        f"{CAMERA_HEIGHT_RANGE[0]:.2f}-{CAMERA_HEIGHT_RANGE[1]:.2f}; randomised scenes only)",
    )
    g.add_argument(
        "--tools",
        type=fraction,
        default=0.0,
        metavar="FRACTION",
        help="probability that an object is a procedural tool (hammer, screwdriver, wrench, pliers, "
        "spanner, file) instead of a random_urdfs object (default 0)",
    )
    g.add_argument(
        "--fingers",
        default=None,
        metavar="cell|CONFIG.yaml",
        help="label with a cell's fingers: the gap they close to and the fingertips' lowest height, read from its "
        "calibration (gripper.min_opening, gripper.table_clearance; cell: the simulated cell's, "
        "sim.cell.fingers.CELL_CONFIG); default: the simulated gripper's, sim.gripper.SIM_FINGERS",
    )
    g.add_argument(
        "--closed-gap",
        type=float,
        default=None,
        metavar="M",
        help="gap the fingers close to, in metres (default: --fingers', else the simulated gripper's, fully closed)",
    )
    g.add_argument(
        "--tip-clearance",
        type=float,
        default=None,
        metavar="M",
        help="the fingertips' lowest height above the table, in metres (default: --fingers', else the simulated "
        "gripper's)",
    )
    g.add_argument(
        "--engine",
        choices=ENGINES,
        default="local",
        help="local: worker processes on this machine; ray: Ray tasks (pip install '.[cluster]')",
    )
    g.add_argument(
        "--workers",
        type=positive_int,
        default=None,
        help="local: worker processes (default: one per CPU); ray: tasks at a time (default: the cluster's CPUs)",
    )
    g.add_argument(
        "--ray-address",
        default=None,
        help="Ray cluster to join (e.g. auto, ray://head:10001); default: a local Ray instance (--engine ray)",
    )
    _add_scene_options(g, TRAIN_OBJECTS)
    g.set_defaults(func=_generate)

    e = subparsers.add_parser(
        "evaluate",
        help="grasp success / clutter clearance of a model and baselines",
        description="Execute each planner's top grasp on the same rendered scenes.",
    )
    src = e.add_mutually_exclusive_group()
    src.add_argument("--model", type=Path, help="ONNX model following the contract")
    src.add_argument("--service", help="URL of a running grasp service, e.g. http://127.0.0.1:8000")
    e.add_argument("--service-model", default=None,
                   help="the service's model query value (default: the default of models/manifest.json)")
    e.add_argument("--name", default=None, help="planner name in the results (default: the model's name)")
    e.add_argument(
        "--baselines",
        default="random,heuristic",
        help="comma-separated baselines to run beside the model: random, heuristic, or none",
    )
    _add_evaluation_scenes(e, 50, 10, "folder for results.json and contact sheets")
    e.set_defaults(func=_evaluate)

    c = subparsers.add_parser(
        "calibrate",
        help="executed trials of a model's top grasps: reliability diagram, calibration error, Platt fit",
        description="Execute ranks 1..R of the model's grasps on every scene; (score, lifted) per trial.",
    )
    c.add_argument("--model", type=Path, required=True, help="ONNX model following the contract")
    c.add_argument("--ranks", type=positive_int, default=5, help="grasps executed per scene (ranks 1..R)")
    _add_evaluation_scenes(c, 100, 20, "folder for trials.json and reliability.png")
    c.set_defaults(func=_calibrate)


def _finger_fields(args: argparse.Namespace) -> dict:
    """``closed_gap`` / ``tip_clearance`` of ``GenerateConfig``: ``--fingers``' (a cell's calibration), each
    overridden by its own flag; none given: the config's defaults."""
    given = {k: v for k in ("closed_gap", "tip_clearance") if (v := getattr(args, k)) is not None}
    if args.fingers is None:
        return given
    from sim.cell.fingers import fingers_from

    fingers = fingers_from(args.fingers)
    return {"closed_gap": fingers.closed_gap, "tip_clearance": fingers.tip_clearance, **given}


def _generate(args: argparse.Namespace) -> int:
    from sim.engines import EngineError
    from sim.generate import GenerateConfig, generate
    from sim.objects import ReservedObjectError

    try:
        fingers = _finger_fields(args)
    except ValueError as exc:  # robot.calibration.CalibrationError: no calibration
        print(f"error: --fingers: {exc}", file=sys.stderr)
        return 2
    cfg = GenerateConfig(
        scenes=args.scenes,
        n_antipodal=args.antipodal,
        n_random=args.random,
        model=str(args.model) if args.model else None,
        n_model=args.model_grasps,
        camera_height=args.camera_height,
        tool_fraction=args.tools,
        **fingers,
        **_scene_fields(args),
    )
    try:
        summary = generate(
            cfg, args.out, args.workers, not args.quiet, engine=args.engine, ray_address=args.ray_address
        )
    except (ReservedObjectError, ValueError, EngineError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(json.dumps({k: v for k, v in summary.items() if k != "config"}))
    return 0


def _evaluate_config(args: argparse.Namespace) -> EvaluateConfig:
    """The scenes of ``evaluate`` and ``calibrate`` from their shared options."""
    from sim.evaluate import EvaluateConfig

    return EvaluateConfig(single_scenes=args.single, clutter_scenes=args.clutter, **_scene_fields(args))


def _scene_fields(args: argparse.Namespace) -> dict:
    """The scene-drawing fields that ``GenerateConfig`` and ``EvaluateConfig`` share, from their options."""
    return {
        "min_objects": args.min_objects,
        "max_objects": args.max_objects,
        "objects": args.objects,
        "seed": args.seed,
        "physics": args.physics,
        "randomise": not args.no_randomise,
        "object_scale": args.object_scale,
        "setup": args.setup,
    }


def _evaluate(args: argparse.Namespace) -> int:
    from sim.evaluate import run_evaluation
    from sim.planners import HeuristicPlanner, ModelPlanner, OnnxModel, RandomPlanner, ServiceModel

    planners = []
    extra: dict = {}
    if args.model is not None:
        if not args.model.exists():
            print(f"error: model {args.model} not found", file=sys.stderr)
            return 2
        model = OnnxModel(args.model)
        planners.append(ModelPlanner(model, args.name or model.metadata.get("model_name") or args.model.stem))
        extra["model"] = {"path": str(args.model), "metadata": model.metadata}
    elif args.service:
        service_model = ServiceModel(args.service, args.service_model)
        planners.append(ModelPlanner(service_model, args.name or "service"))
        extra["model"] = {"service": args.service, "model": service_model.model}
    known = {"random": RandomPlanner, "heuristic": HeuristicPlanner}
    for name in filter(None, (s.strip() for s in args.baselines.split(","))):
        if name == "none":
            continue
        if name not in known:
            print(f"error: unknown baseline {name!r}; choose from {sorted(known)} or none", file=sys.stderr)
            return 2
        planners.append(known[name]())
    if not planners:
        print("error: nothing to evaluate (give --model or --service, or baselines)", file=sys.stderr)
        return 2
    cfg = _evaluate_config(args)
    try:
        results = run_evaluation(cfg, planners, args.out, progress=not args.quiet, extra=extra)
    except (ValueError, RuntimeError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    brief = {
        name: {
            "single_success": results["single"][name]["success_rate"],
            "clutter_clearance": results["clutter"][name]["clearance_rate"],
            "clutter_attempt_success": results["clutter"][name]["attempt_success_rate"],
        }
        for name in results["single"]
    }
    print(json.dumps(brief))
    return 0


def _calibrate(args: argparse.Namespace) -> int:
    from sim.calibrate import run_calibration_trials
    from sim.planners import OnnxModel

    if not args.model.exists():
        print(f"error: model {args.model} not found", file=sys.stderr)
        return 2
    cfg = _evaluate_config(args)
    model = OnnxModel(args.model, top_k=args.ranks)
    title = f"{args.model.name}: objects {args.objects}, seed {args.seed}"
    try:
        summary = run_calibration_trials(cfg, model, args.ranks, args.out, title, progress=not args.quiet)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(json.dumps({k: v for k, v in summary.items() if k != "reliability"}))
    return 0


def main(argv: list[str] | None = None) -> int:
    """``python -m sim generate|evaluate|calibrate ...``."""
    parser = argparse.ArgumentParser(prog="python -m sim", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    add_subcommands(sub)
    args = parser.parse_args(argv)
    return int(args.func(args))
