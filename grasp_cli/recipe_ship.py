"""The ship stage: the run's exported model (and checkpoint) into the models folder through ``grasp.manifest.ship``.

``grasp.manifest.ship`` names the file by version, lists it in the manifest and refuses to replace a shipped file
or entry unless forced.  Before it, this stage checks what the service will check (the file's metadata makes it
the entry's alias and version), and one rule of its own: a model that the recipe's choose stage did not choose on
validation is not shipped unless forced.
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path
from typing import Any

from grasp_cli.recipe_spec import RecipeError
from grasp_cli.recipe_stages import Context


def source_commit(root: Path) -> str:
    """The repository's HEAD commit (what the recipe ran from), or ``unknown`` outside git."""
    proc = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True)
    return proc.stdout.strip() if proc.returncode == 0 else "unknown"


def _percent(value: float, spread: float | None = None) -> str:
    return f"{100 * value:.1f} %" + (f" ± {100 * spread:.1f}" if spread is not None else "")


def run_figures(ctx: Context) -> dict[str, str]:
    """Headline figures of this run's evaluate stage, as the manifest writes them (``"85.0 % ± 4.3"``)."""
    outputs, figures = ctx.outputs.get("evaluate", {}), {}
    if "cornell" in outputs:
        summary = json.loads(Path(outputs["cornell"]).read_text())["summary"]
        figures |= {f"cornell_validation_{k}": _percent(summary[k]) for k in ("top1", "top5")}
    if "heldout" in outputs and ctx.recipe.model != "objdet":
        rows = json.loads(Path(outputs["heldout"]).read_text())["planners"].get(f"v{ctx.recipe.version}", {})
        for key, name in (("single_success", "sim_heldout_single"), ("clutter_attempt_success",
                                                                      "sim_heldout_clutter_attempts")):
            if key in rows:
                figures[name] = _percent(rows[key]["mean"], rows[key]["stdev"])
    elif "heldout" in outputs:
        physical = json.loads(Path(outputs["heldout"]).read_text())["framings"]["physical"]
        figures["heldout_cell_map50"] = f"{physical['map50']:.3f}"
    return figures | ({"measured_in": _relative(ctx.run / "evaluate", ctx.recipe.root)} if figures else {})


def _relative(path: Path, root: Path) -> str:
    """``path`` relative to the repository (a manifest must not carry this machine's absolute paths)."""
    try:
        return path.resolve().relative_to(root.resolve()).as_posix()
    except ValueError:
        return str(path)


def ship_model(ctx: Context, s: dict[str, Any]) -> dict:
    """Ship ``ctx.onnx()`` as ``s["role"]`` / ``s["alias"]`` with the evaluate stage's figures (``figures``: more, or
    others; ``checkpoint: false``: no checkpoint kept; ``default: true``: it becomes the store's default); returns where
    it went."""
    from grasp import manifest
    from service.engine import read_model_info

    choice = ctx.outputs.get("choose")
    if choice and choice["chosen"] != choice["candidate"] and not ctx.force:
        raise RecipeError(f"the choose stage preferred {choice['chosen']} on validation ({choice['choice']}); "
                          "not shipping this run's model without --force")
    recipe, onnx = ctx.recipe, Path(ctx.onnx())
    name = f"{recipe.model}-v{recipe.version}"
    info = read_model_info(onnx)
    if (info.alias, info.version) != (s["alias"], recipe.version):
        raise RecipeError(f"{onnx}: its metadata makes it {info.alias} version {info.version}, the ship stage "
                          f"says {s['alias']} version {recipe.version}")
    checkpoint = ctx.latest("checkpoint") if s.get("checkpoint", True) else None
    entry = {"name": name, "role": s["role"], "alias": s["alias"], "version": recipe.version,
             "recipe": str(recipe.path.resolve().relative_to(recipe.root)), "source_commit": source_commit(recipe.root),
             "checkpoint": f"checkpoints/{name}.pt" if checkpoint else "",
             "figures": run_figures(ctx) | dict(s.get("figures") or {})}
    try:
        shipped = manifest.ship(ctx.models_dir, entry, onnx, checkpoint_file=Path(checkpoint) if checkpoint else None,
                                default=s["alias"] if s.get("default") else None, force=ctx.force)
    except manifest.ShipRefused as e:
        raise RecipeError(f"{e}; rerun with --force to replace it") from None
    return {"shipped": str(shipped), "manifest": str(ctx.models_dir / manifest.MANIFEST_NAME), "figures": []}
