"""The ship stage: the run's exported model into the models folder through ``grasp.manifest.ship``.

``grasp.manifest.ship`` names the file by version, records it in the manifest and refuses to replace a shipped
file or entry unless forced; this stage adds one rule of its own: a model the recipe's choose stage did not
choose on validation is not shipped unless forced.
"""

from __future__ import annotations

import subprocess
from pathlib import Path
from typing import Any

from grasp_cli.recipe_spec import RecipeError
from grasp_cli.recipe_stages import Context


def source_commit(root: Path) -> str:
    """The repository's HEAD commit (what the recipe ran from), or ``unknown`` outside git."""
    proc = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True)
    return proc.stdout.strip() if proc.returncode == 0 else "unknown"


def ship_model(ctx: Context, s: dict[str, Any]) -> dict:
    """Ship ``ctx.onnx()`` as role ``s["role"]`` / alias ``s["alias"]``; returns where it went."""
    try:
        from grasp import manifest
    except ImportError:
        raise RecipeError("the ship stage needs grasp.manifest (models/manifest.json), which is not here yet") from None
    choice = ctx.outputs.get("choose")
    if choice and choice["chosen"] != choice["candidate"] and not ctx.force:
        raise RecipeError(f"the choose stage preferred {choice['chosen']} on validation ({choice['choice']}); "
                          "not shipping this run's model without --force")
    recipe = ctx.recipe
    entry = {"name": f"{recipe.model}-v{recipe.version}", "version": recipe.version,
             "recipe": str(recipe.path.resolve().relative_to(recipe.root)),
             "source_commit": source_commit(recipe.root), **s}
    shipped = manifest.ship(ctx.models_dir, entry, Path(ctx.onnx()), force=ctx.force)
    return {"shipped": str(shipped), "models_dir": str(ctx.models_dir), "figures": []}
