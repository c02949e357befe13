"""The detector's recipe stages: ``grasp export``, its per-class thresholds chosen on validation tool scenes, and
the held-out cell-frame figures (what the objdet version scripts ran; docs/HISTORY.md), as child processes.

The thresholds are v4's no-false-found rule (``loadtest/tools_cell_detect.py --choose``) on the cell frames of the
validation scenes from ``start``; the fresh validation scenes after them give recall and absent tools found at
those thresholds (``scripts/join_validation.py``, ``scripts/edge_margin.py``); the thresholds are stamped into a
copy of the export with the recipe's version.
"""

from __future__ import annotations

import json
from typing import Any

from grasp_cli.recipe_stages import Context, _export, _figures, flags, script, scripts

DETECT = "loadtest/tools_cell_detect.py"


def export(ctx: Context, s: dict[str, Any]) -> dict:
    """The checkpoint exported by ``grasp export`` (its contract and parity checks; ``symmetries``: averaged over
    them), as the raw model the thresholds are chosen on."""
    out = ctx.dir("export") / "objdet-raw.onnx"
    _export(ctx, ctx.checkpoint(), out, f"{ctx.recipe.version}-raw", s.get("symmetries", ""))
    return {"onnx": str(out), "figures": []}


def choose(ctx: Context, s: dict[str, Any]) -> dict:
    """Per-class thresholds on ``scenes`` validation scenes from ``start``, checked on as many fresh ones after (the
    two halves side by side)."""
    out, raw = ctx.dir("choose"), ctx.onnx()
    start, scenes = int(s["start"]), int(s["scenes"])
    chosen_on, fresh = out / "validation-a.json", out / "validation-b.json"
    scripts(ctx, *((DETECT, "--detector", raw, "--start", first, "--scenes", scenes, *choose_flag, "--detections",
                    "--quiet", "--out", report)
                   for first, report, choose_flag in ((start, chosen_on, ["--choose"]), (start + scenes, fresh, []))))
    slim, joined = out / "cell-validation.json", out / "validation-joined.json"
    script(ctx, "scripts/join_validation.py", chosen_on, fresh, "--slim", slim, "--out", joined)
    script(ctx, "scripts/edge_margin.py", joined, "--split", start + scenes, "--margins", "",
           "--out", out / "fresh-validation.json")
    physical = json.loads(slim.read_text())["framings"]["physical"]
    stamped = out / f"objdet-v{ctx.recipe.version}.onnx"
    script(ctx, "-m", "export.objdet", "--stamp", raw, stamped, "--version", ctx.recipe.version,
           "--conf-threshold", physical["chosen_threshold"],
           "--conf-thresholds", json.dumps(physical["chosen_thresholds"], separators=(",", ":")))
    return {"onnx": str(stamped), "thresholds": str(slim), "fresh_validation": str(out / "fresh-validation.json"),
            "figures": []}


def evaluate(ctx: Context, s: dict[str, Any]) -> dict:
    """The held-out scenes' cell frames: mAP, recall and absent tools found, and a contact sheet."""
    out = ctx.dir("evaluate")
    script(ctx, DETECT, "--detector", ctx.onnx(), "--quiet", "--out", out / "cell-heldout.json",
           "--sheet", out / "cell-heldout.png", *flags(s))
    return {"heldout": str(out / "cell-heldout.json"), "figures": _figures(out)}
