"""``grasp recipe``: run a model's recipe (``recipes/*.yaml``) stage by stage, resuming after the last finished one.

Each stage writes ``RUN/STAGE/done.json`` (its outputs, the hash of its settings and of every earlier stage's,
its time); a rerun skips a stage whose marker matches and reruns it afresh, and every stage after it, when the
settings changed.  A stage interrupted before its marker resumes from what it left (training from ``last.pt``,
generation and evaluation scene by scene).  ``--smoke``: the recipe's shortened run (its ``smoke`` overrides;
tiny data, minutes).  Nothing is written into ``models/`` unless ``--ship`` is given, and the ship stage never
replaces a shipped model without ``--force``.  The user guide: docs/RECIPES.md.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from pathlib import Path

from grasp_cli.recipe_spec import Recipe, RecipeError, load_recipe
from grasp_cli.recipe_stages import DONE, Context, StageError

STARTED = "started"  # RUN/STAGE/started: the settings hash a stage began with (its partial work resumes with it)


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("recipe", help="run a model's recipe (recipes/*.yaml), resuming by stage",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    actions = p.add_subparsers(dest="recipe_command", required=True)
    run = actions.add_parser("run", help="run the recipe's stages (resumes after the last finished one)")
    run.add_argument("recipe", type=Path, help="a recipe file, e.g. recipes/multigrasp.yaml")
    run.add_argument("--out", type=Path, default=None, help="run folder (default runs/NAME, runs/NAME-smoke)")
    run.add_argument("--from", dest="from_stage", default=None, metavar="STAGE",
                     help="rerun from this stage even if it finished (the stages before it must have)")
    run.add_argument("--until", default=None, metavar="STAGE", help="stop after this stage")
    run.add_argument("--smoke", action="store_true", help="the shortened run: small data, one short epoch")
    run.add_argument("--ship", action="store_true", help="also run the ship stage (writes the models folder)")
    run.add_argument("--force", action="store_true", help="let the ship stage replace a shipped model")
    run.add_argument("--models-dir", type=Path, default=None, help="where the ship stage ships (default models/)")
    run.set_defaults(func=run_command)
    show = actions.add_parser("show", help="check a recipe and list its stages and what a run has finished")
    show.add_argument("recipe", type=Path)
    show.add_argument("--out", type=Path, default=None)
    show.add_argument("--smoke", action="store_true")
    show.set_defaults(func=show_command)


def run_folder(recipe: Recipe, out: Path | None, smoke: bool) -> Path:
    return out if out is not None else recipe.root / "runs" / (recipe.name + ("-smoke" if smoke else ""))


def _marker(run: Path, kind: str) -> dict | None:
    path = run / kind / DONE
    return json.loads(path.read_text()) if path.is_file() else None


def _index(names: list[str], stage: str | None, flag: str, default: int) -> int:
    if stage is None:
        return default
    if stage not in names:
        raise RecipeError(f"{flag} {stage}: the recipe's stages are {', '.join(names)}")
    return names.index(stage)


def run_recipe(recipe: Recipe, run: Path, smoke: bool = False, from_stage: str | None = None,
               until: str | None = None, ship: bool = False, force: bool = False,
               models_dir: Path | None = None) -> dict[str, dict]:
    """Run (or resume) ``recipe`` in ``run``; returns each stage's outputs.  Prints progress and where files went."""
    from grasp_cli.recipe_stages import stages_for

    names = recipe.stage_names()
    first = _index(names, from_stage, "--from", len(names))
    last = _index(names, until, "--until", len(names) - 1)
    if "ship" in names and not ship:
        last = min(last, names.index("ship") - 1)
    models_dir = models_dir or recipe.root / "models"
    if smoke and ship and models_dir.resolve() == (recipe.root / "models").resolve():
        raise RecipeError("a smoke run never ships into models/ (its model is a few steps trained); "
                          "give --models-dir to try the ship stage elsewhere")
    digests = recipe.digests(smoke)
    ctx = Context(recipe, run, smoke, models_dir=models_dir, force=force)
    run.mkdir(parents=True, exist_ok=True)
    stale = False
    for i, stage in enumerate(recipe.stages[: last + 1]):
        head = f"[{i + 1}/{last + 1}] {stage.kind}"
        marker = _marker(run, stage.kind)
        fresh = marker is not None and marker["digest"] == digests[stage.kind]
        if fresh and not stale and i < first:
            ctx.outputs[stage.kind] = marker["outputs"]
            print(f"{head}: finished ({marker['seconds']:.0f} s), skipped", flush=True)
            continue
        if i < first and from_stage is not None:
            raise RecipeError(f"--from {from_stage}: stage {stage.kind} before it has not finished with these "
                              "settings; run without --from")
        stale = True
        started = run / stage.kind / STARTED
        if marker is not None or (started.is_file() and started.read_text() != digests[stage.kind]):
            shutil.rmtree(run / stage.kind)  # finished or begun with other settings, or rerun by --from: afresh
        started.parent.mkdir(parents=True, exist_ok=True)
        started.write_text(digests[stage.kind])
        reason = ("rerun" if fresh else "settings changed") if marker else "not run yet, or resumed"
        print(f"{head}: running ({reason}) ...", flush=True)
        t0 = time.perf_counter()
        ctx.stage = stage.kind
        outputs = stages_for(recipe.model)[stage.kind](ctx, stage.effective(smoke))
        seconds = time.perf_counter() - t0
        ctx.outputs[stage.kind] = outputs
        (run / stage.kind / DONE).write_text(json.dumps(
            {"stage": stage.kind, "digest": digests[stage.kind], "settings": stage.effective(smoke),
             "outputs": outputs, "seconds": round(seconds, 1), "finished": time.strftime("%Y-%m-%dT%H:%M:%S")},
            indent=1) + "\n")
        print(f"{head}: done in {seconds:.0f} s", flush=True)
        _print_outputs(outputs)
    return ctx.outputs


def _print_outputs(outputs: dict) -> None:
    for key, value in outputs.items():
        if key == "figures":
            for figure in value:
                print(f"    figure: {figure}")
        else:
            print(f"    {key}: {value}")


def run_command(args: argparse.Namespace) -> int:
    recipe = load_recipe(args.recipe)
    run = run_folder(recipe, args.out, args.smoke)
    try:
        outputs = run_recipe(recipe, run, args.smoke, args.from_stage, args.until, args.ship, args.force,
                             args.models_dir)
    except StageError as e:
        print(f"grasp recipe: {e}", file=sys.stderr)
        return 1
    print(json.dumps({"run": str(run), "stages": list(outputs)}))
    return 0


def show_command(args: argparse.Namespace) -> int:
    recipe = load_recipe(args.recipe)
    run = run_folder(recipe, args.out, args.smoke)
    digests = recipe.digests(args.smoke)
    print(f"{recipe.name}: {recipe.model} v{recipe.version}, parent {recipe.parent}; run folder {run}")
    for stage in recipe.stages:
        marker = _marker(run, stage.kind)
        state = ("finished" if marker["digest"] == digests[stage.kind] else "settings changed") if marker else "to run"
        print(f"  {stage.kind:<10} {state:<17} {json.dumps(stage.effective(args.smoke))}")
    return 0
