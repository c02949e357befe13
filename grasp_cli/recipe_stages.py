"""What each recipe stage does: the commands the version scripts ran, called with the recipe's settings.

Every stage is a function ``(ctx, settings) -> outputs``: ``settings`` are its recipe entry (smoke overrides
applied), its files go under ``ctx.dir(kind)``, and ``outputs`` (paths, chosen values, ``figures``) go into the
stage's done-marker, where later stages and reruns find them.  The grasp nets run the ``grasp`` command in this
process (``grasp_cli.main.main``); the scripts and the detector's tools run as child processes.
"""

from __future__ import annotations

import json
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from grasp_cli.recipe_spec import Recipe, RecipeError, objects_of

DONE = "done.json"
COMMANDS_LOG = "commands.log"
SIM_TABLE = "scripts/sim_table.py"
CODE_ROOT = Path(__file__).resolve().parents[1]  # where scripts/ is (a recipe may live elsewhere)


class StageError(RuntimeError):
    """A stage's command failed; the message names the command."""


@dataclass
class Context:
    """One run of a recipe: where it writes, what earlier stages made, and whether it is the smoke run."""

    recipe: Recipe
    run: Path
    smoke: bool
    outputs: dict[str, dict] = field(default_factory=dict)
    models_dir: Path = Path("models")
    force: bool = False
    stage: str = ""  # the stage running now: its commands' output goes to RUN/STAGE/commands.log

    def grasp(self, *argv: Any) -> None:
        log = self.dir(self.stage) / COMMANDS_LOG
        with open(log, "a") as f:
            f.write("$ grasp " + " ".join(map(str, argv)) + "\n")
        grasp(*argv, log=log)

    def dir(self, kind: str) -> Path:
        path = self.run / kind
        path.mkdir(parents=True, exist_ok=True)
        return path

    def latest(self, key: str) -> str | None:
        """The newest output ``key`` (``checkpoint``, ``onnx``) of the finished stages."""
        found = [o[key] for o in self.outputs.values() if key in o]
        return found[-1] if found else None

    def checkpoint(self) -> str:
        found = self.latest("checkpoint") or parent_checkpoint(self.recipe)
        if found is None:
            raise RecipeError(f"{self.recipe.path}: no checkpoint yet (no parent, and no train stage before this)")
        return found

    def onnx(self) -> str:
        found = self.latest("onnx")
        if found is None:
            raise RecipeError(f"{self.recipe.path}: no exported model yet (put an export stage before this one)")
        return found


def parent_checkpoint(recipe: Recipe) -> str | None:
    """The parent's checkpoint: a file, or the last checkpoint of the parent recipe's finished run."""
    from grasp_cli.recipe_spec import load_recipe

    if recipe.parent is None:
        return None
    parent = recipe.resolve(recipe.parent)
    if parent.suffix not in (".yaml", ".yml"):
        return str(parent)
    upstream = load_recipe(parent)
    run = upstream.root / "runs" / upstream.name
    found = [json.loads(m.read_text())["outputs"].get("checkpoint") for m in sorted(run.glob(f"*/{DONE}"),
                                                                                    key=lambda p: p.stat().st_mtime)]
    found = [f for f in found if f]
    if not found:
        raise RecipeError(f"{recipe.path}: parent recipe {recipe.parent} has no finished run with a checkpoint in "
                          f"{run}; run `grasp recipe run {recipe.parent}` first")
    return found[-1]


def flags(settings: dict[str, Any]) -> list[str]:
    """``{"warmup-epochs": 0.1, "augment": {...}, "quiet": True}`` -> ``--warmup-epochs 0.1 --augment {...}
    --quiet`` (False and None: left out)."""
    argv: list[str] = []
    for key, value in settings.items():
        flag = "--" + key.replace("_", "-")
        if value is True:
            argv.append(flag)
        elif value is False or value is None:
            continue
        elif isinstance(value, list):
            argv += [flag, *map(str, value)]
        elif isinstance(value, dict):
            argv += [flag, json.dumps(value)]
        else:
            argv += [flag, str(value)]
    return argv


def grasp(*argv: Any, log: Path | None = None) -> None:
    """Run a ``grasp`` subcommand in this process (its stdout appended to ``log``); raise :class:`StageError` if it
    fails."""
    import contextlib
    import io

    from grasp_cli.main import main

    args = [str(a) for a in argv]
    with contextlib.ExitStack() as stack:
        out = stack.enter_context(open(log, "a")) if log else io.StringIO()
        stack.enter_context(contextlib.redirect_stdout(out))
        try:
            code = main(args)
        except SystemExit as e:  # argparse: a setting the command does not know
            code = e.code if isinstance(e.code, int) else 2
    if code:
        raise StageError(f"`grasp {' '.join(args)}` failed with exit status {code}")


def _command(argv: tuple[Any, ...]) -> list[str]:
    args = [str(a) for a in argv]
    if args[0] == "-m":  # a module: python -m NAME ...
        return [sys.executable, *args]
    return [sys.executable if args[0].endswith(".py") else "bash", str(CODE_ROOT / args[0]), *args[1:]]


def scripts(ctx: Context, *commands: tuple[Any, ...], env: dict[str, str] | None = None) -> list[str]:
    """Run scripts of this repository side by side (``.py`` with this Python, ``.sh`` with bash; ``"-m", NAME``: a
    module) from its root, their stderr in the stage's commands.log; returns each one's stdout."""
    import os

    log = ctx.dir(ctx.stage or "scripts") / COMMANDS_LOG
    with open(log, "a") as f:
        f.writelines("$ " + " ".join(map(str, c)) + "\n" for c in commands)
    environment = {**os.environ, "PYTHON": sys.executable, **(env or {})}
    procs = [subprocess.Popen(_command(c), cwd=CODE_ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                              env=environment) for c in commands]
    results = [(c, *p.communicate(), p.returncode) for c, p in zip(commands, procs, strict=True)]
    with open(log, "a") as f:
        f.writelines(err for _, _, err, _ in results)
    for command, _, err, code in results:
        if code:
            raise StageError(f"`{' '.join(map(str, command))}` failed with exit status {code}:\n{err[-2000:]}")
    return [out for _, out, _, _ in results]


def script(ctx: Context, *argv: Any, env: dict[str, str] | None = None) -> str:
    """Run one script (:func:`scripts`); returns its stdout."""
    return scripts(ctx, argv, env=env)[0]


def _objects(ctx: Context, settings: dict[str, Any]) -> dict[str, Any]:
    """``settings`` with its split name (``objects: validation``) replaced by the ids that split names."""
    if "objects" in settings:
        return {**settings, "objects": objects_of(ctx.recipe, settings["objects"])}
    return settings


def _figures(folder: Path) -> list[str]:
    return sorted(str(p) for p in folder.rglob("*.png"))


def _export(ctx: Context, checkpoint: str, out: Path, version: str, symmetries: str = "") -> str:
    parity = ctx.recipe.resolve(ctx.recipe.parity) if ctx.recipe.parity else None
    ctx.grasp("export", checkpoint, "--out", out, "--version", version,
          *(["--data", parity] if parity else []), *(["--symmetries", symmetries] if symmetries else []))
    return str(out)


def _data_root(ctx: Context, path: str) -> str:
    if path == "stage:generate":
        if "generate" not in ctx.outputs:
            raise RecipeError(f"{ctx.recipe.path}: data names the generate stage's scenes, but no generate stage ran")
        return ctx.outputs["generate"]["data"]
    return str(ctx.recipe.resolve(path))


def generate(ctx: Context, s: dict[str, Any]) -> dict:
    """Physics-labelled scenes (``grasp sim generate``); ``proposer``: a net whose own top grasps are executed too."""
    s, out = dict(s), ctx.dir("generate")
    proposer = s.pop("proposer", None)
    if proposer:
        model = _export(ctx, str(ctx.recipe.resolve(proposer["checkpoint"])), out / "proposer.onnx",
                        str(proposer.get("version", "proposer")), proposer.get("symmetries", ""))
        s["model"] = model
    ctx.grasp("sim", "generate", "--out", out / "data", *flags(_objects(ctx, s)))
    return {"data": str(out / "data"), "figures": []}


def train_argv(ctx: Context, s: dict[str, Any], init: str | None) -> list[str]:
    """The ``grasp train`` command line of the train stage (its settings less ``reset-init``)."""
    data = ctx.recipe.training_data(ctx.smoke)
    return ["train", "--model", ctx.recipe.model, "--data", *(_data_root(ctx, d.path) for d in data),
            "--data-repeat", *(str(d.repeat) for d in data), *(["--init", init] if init else []),
            *(["--split", ctx.recipe.splits["cornell"]] if "cornell" in ctx.recipe.splits else []),
            "--out", str(ctx.dir("train")), *flags({k: v for k, v in s.items() if k != "reset-init"})]


def train(ctx: Context, s: dict[str, Any]) -> dict:
    """``grasp train`` over the recipe's data from its parent (``reset-init``: the parent's calibration dropped)."""
    out, init = ctx.dir("train"), parent_checkpoint(ctx.recipe)
    if s.get("reset-init"):
        ctx.grasp("calibrate", "--checkpoint", init, "--reset", "--out", out / "init.pt")
        init = str(out / "init.pt")
    ctx.grasp(*train_argv(ctx, s, init))
    return {"checkpoint": str(out / "best.pt"), "log": str(out / "log.jsonl"), "figures": [str(out / "curves.png")]}


def _opening(ctx: Context, checkpoint: str, choice: float | dict) -> float:
    """The opening scale: a number, or chosen by the validation sweep (in the simulation, and the cell if asked)."""
    if not isinstance(choice, dict):
        return float(choice)
    out = ctx.dir("calibrate")
    raw = _export(ctx, checkpoint, out / "raw.onnx", f"{ctx.recipe.version}-raw")
    scales = [str(k) for k in choice["scales"]]
    sweep = _objects(ctx, {k: v for k, v in choice.items() if k in ("seed", "single", "clutter")})
    script(ctx, "scripts/opening_sweep.py", raw, out / "opening-sweep", "--scales", *scales, *flags(sweep))
    if not choice.get("cell", True):
        return float(json.loads((out / "opening-sweep" / "sweep.json").read_text())["chosen"])
    trials = {"TRIALS": str(choice["cell-trials"])} if "cell-trials" in choice else {}
    script(ctx, "scripts/opening_sweep_cell.sh", checkpoint, out / "opening-sweep-cell", *scales, env=trials)
    table = script(ctx, "scripts/opening_choice.py", out / "opening-sweep" / "sweep.json",
                   out / "opening-sweep-cell" / "cell.json")
    (out / "opening-choice.txt").write_text(table)
    return float(table.split()[-1])


def calibrate(ctx: Context, s: dict[str, Any]) -> dict:
    """The opening scale (given, or chosen on validation) then the score's Platt fit on validation trials."""
    out, checkpoint = ctx.dir("calibrate"), ctx.checkpoint()
    scale = _opening(ctx, checkpoint, s.get("opening", 1.0))
    ctx.grasp("calibrate", "--checkpoint", checkpoint, "--opening-scale", scale, "--out", out / "opened.pt")
    result = {"checkpoint": str(out / "opened.pt"), "opening_scale": scale}
    if "trials" in s:
        opened = _export(ctx, str(out / "opened.pt"), out / "opened.onnx", ctx.recipe.version, s.get("symmetries", ""))
        trials = []
        for setup in _setups(s["trials"]):  # pooled over the setup families
            folder = out / ("calibration-val" if setup is None else f"calibration-val-{setup}")
            settings = {k: v for k, v in s["trials"].items() if k not in SCENE_KEYS} | {"setup": setup}
            ctx.grasp("sim", "calibrate", "--model", opened, "--out", folder, "--quiet",
                      *flags(_objects(ctx, settings)))
            trials.append(folder / "trials.json")
        ctx.grasp("calibrate", "--checkpoint", out / "opened.pt", "--trials", *trials, "--out", out / "calibrated.pt")
        result["checkpoint"] = str(out / "calibrated.pt")
    return {**result, "figures": _figures(out)}


def export(ctx: Context, s: dict[str, Any]) -> dict:
    """``grasp export`` (the contract and parity checks included) of the latest checkpoint, under the run."""
    from export.onnx_export import check_contract
    from grasp.onnx_contract import open_session

    out = ctx.dir("export") / s.get("file", f"{ctx.recipe.model}.onnx")
    _export(ctx, ctx.checkpoint(), out, ctx.recipe.version, s.get("symmetries", ""))
    meta = open_session(out).get_modelmeta().custom_metadata_map
    check_contract(out, int(meta["input_size"]))
    return {"onnx": str(out), "model_name": meta["model_name"], "model_version": meta["model_version"],
            "figures": []}


SCENE_KEYS = ("seeds", "against", "cornell", "setups", "setup")  # a choose / evaluate entry's keys that are not flags


def _setups(s: dict[str, Any]) -> list[str | None]:
    """The setup families (sim.setups) a choose or evaluate stage runs on: ``setups``, else ``setup``, else the
    nominal camera (None)."""
    return list(s.get("setups") or [s.get("setup")])


def _evaluate(ctx: Context, name: str, model: str, seed: int, out: Path, s: dict[str, Any],
              setup: str | None = None) -> Path:
    run = out / (f"{name}-s{seed}" if setup is None else f"{name}-{setup}-s{seed}")
    if not (run / "results.json").is_file():
        settings = {k: v for k, v in s.items() if k not in SCENE_KEYS} | {"setup": setup}
        ctx.grasp("sim", "evaluate", "--model", model, "--name", name, "--seed", seed, "--out", run, "--quiet",
                  *flags(_objects(ctx, settings)))
    return run


def _candidate(ctx: Context, name: str, spec: dict[str, Any], out: Path) -> str:
    """An ``against`` model: an ONNX file, or a checkpoint exported (``symmetries``) into the stage's folder."""
    path = str(ctx.recipe.resolve(spec.get("onnx") or spec["checkpoint"]))
    if path.endswith(".onnx"):
        return path
    return _export(ctx, path, out / f"{name}.onnx", name, spec.get("symmetries", ""))


def choose(ctx: Context, s: dict[str, Any]) -> dict:
    """This run's model against others on validation seeds (of every setup family in ``setups``, pooled); the best
    mean of single and clutter success wins."""
    out = ctx.dir("choose")
    mine = f"v{ctx.recipe.version}"
    models = {mine: ctx.onnx(), **{n: _candidate(ctx, n, spec, out) for n, spec in (s.get("against") or {}).items()}}
    runs = [_evaluate(ctx, name, model, seed, out, s, setup)
            for setup in _setups(s) for seed in s["seeds"] for name, model in models.items()]
    script(ctx, SIM_TABLE, "--choose", *runs, "--out", out / "choice.json")
    chosen = json.loads((out / "choice.json").read_text()).get("chosen")
    if chosen != mine:
        print(f"  choose: the validation rule prefers {chosen}, not this run's {mine}", file=sys.stderr)
    return {"choice": str(out / "choice.json"), "chosen": chosen, "candidate": mine, "figures": _figures(out)}


def evaluate(ctx: Context, s: dict[str, Any]) -> dict:
    """Held-out figures: the simulation over seeds (beside ``baselines`` and the ``against`` models, on the same
    scenes), one table per setup family in ``setups`` (``heldout``: the nominal camera's, ``heldout-<setup>``), and
    Cornell's rectangle metric."""
    out, model = ctx.dir("evaluate"), ctx.onnx()
    result: dict[str, Any] = {}
    against = {n: _candidate(ctx, n, spec, out) for n, spec in (s.get("against") or {}).items()}
    for setup in _setups(s) if s.get("seeds") else []:
        runs = [_evaluate(ctx, f"v{ctx.recipe.version}", model, seed, out, s, setup) for seed in s["seeds"]]
        runs += [_evaluate(ctx, name, path, seed, out, s | {"baselines": "none"}, setup)
                 for name, path in against.items() for seed in s["seeds"]]
        key = "heldout" if setup is None else f"heldout-{setup}"
        script(ctx, SIM_TABLE, *runs, "--out", out / f"{key}.json")
        result[key] = str(out / f"{key}.json")
    if "cornell" in s:
        cornell = dict(s["cornell"])
        data = cornell.pop("data", ctx.recipe.parity)  # default: the parity images, Cornell's crops
        if data is None:
            raise RecipeError(f"{ctx.recipe.path}: stages.evaluate.cornell needs a data folder (or the recipe parity)")
        ctx.grasp("evaluate", "--model", model, "--data", ctx.recipe.resolve(data),
              *(["--split", ctx.recipe.splits["cornell"]] if "cornell" in ctx.recipe.splits else []),
              "--predictions", out / "cornell.json", *flags(cornell))
        result["cornell"] = str(out / "cornell.json")
    return {**result, "figures": _figures(out)}


def ship(ctx: Context, s: dict[str, Any]) -> dict:
    """The exported model into the models folder and its manifest (``grasp.manifest.ship``), never replacing one."""
    from grasp_cli.recipe_ship import ship_model

    return ship_model(ctx, s)


STAGES: dict[str, Callable[[Context, dict[str, Any]], dict]] = {
    "generate": generate, "train": train, "calibrate": calibrate, "export": export, "choose": choose,
    "evaluate": evaluate, "ship": ship,
}


def stages_for(model: str) -> dict[str, Callable[[Context, dict[str, Any]], dict]]:
    """The stage functions of a model: the grasp nets', or the detector's own export, choice and figures."""
    if model != "objdet":
        return STAGES
    from grasp_cli import recipe_objdet

    return {**STAGES, "export": recipe_objdet.export, "choose": recipe_objdet.choose,
            "evaluate": recipe_objdet.evaluate}
