"""The rules that chose shipped models and settings on validation runs (docs/HISTORY.md), on numbers only.

* :func:`seed_table`: ``sim evaluate`` runs' success rates per planner over seeds (``scripts/sim_table.py``);
* :func:`choose_planner`: the planner with the best mean of single-object and clutter attempt success over
  those seeds (multi-grasp v7's eight views, v8 and v9 against their parents: the recipes' choose stage);
* :func:`choose_opening`: the opening scale with the best mean of validation single-object success, clutter
  attempt success and, where measured, the simulated cell's lifts (multi-grasp v4's 1.3:
  ``scripts/opening_sweep.py``, ``scripts/opening_choice.py``).

Every rule is :func:`best_mean`: a tie goes to the candidate listed first.  The detector's per-class
thresholds have their own rule, :func:`grasp.evaluation.detection.per_class_thresholds`.  Imports nothing
heavy, so the scripts that apply these rules to reports never load pybullet.
"""

from __future__ import annotations

import statistics
from collections.abc import Hashable, Mapping, Sequence
from dataclasses import dataclass
from typing import TypeVar

K = TypeVar("K", bound=Hashable)

# A planner's figures in a seed table: name -> (part of results.json, key of its rate)
SEED_FIGURES = {
    "single_success": ("single", "success_rate"),
    "clutter_attempt_success": ("clutter", "attempt_success_rate"),
}
PLANNER_RULE = "best mean of single-object and clutter attempt success, over the runs' seeds"
# The opening sweep's figures: the simulation's (sweep.json rows) and the cell's (cell.json)
SIM_OPENING_FIGURES = ("single", "clutter_attempts")
CELL_OPENING_FIGURE = "lifted"


def best_mean(figures: Mapping[K, Sequence[float]]) -> tuple[dict[K, float], K]:
    """Each candidate's mean figure, and the candidate whose mean is highest (the first listed on a tie)."""
    if not figures:
        raise ValueError("no candidates to choose from")
    means = {k: sum(v) / len(v) for k, v in figures.items()}
    return means, max(means, key=means.__getitem__)


def seed_table(results: Sequence[Mapping]) -> dict[str, dict[str, dict]]:
    """``{planner: {figure: {per_seed, seeds, mean, stdev}}}`` from ``sim evaluate`` results (one seed each, in
    the order given); a run without scenes of a setting adds nothing to that figure."""
    rows: dict[str, dict[str, dict]] = {}
    for res in results:
        for planner in res["single"]:
            for figure, (part, key) in SEED_FIGURES.items():
                if res[part][planner][key] is None:
                    continue
                row = rows.setdefault(planner, {}).setdefault(figure, {"per_seed": [], "seeds": []})
                row["per_seed"].append(res[part][planner][key])
                row["seeds"].append(res["config"]["seed"])
    for figures in rows.values():
        for row in figures.values():
            row["mean"] = statistics.mean(row["per_seed"])
            row["stdev"] = statistics.stdev(row["per_seed"]) if len(row["per_seed"]) > 1 else 0.0
    return rows


def choose_planner(table: Mapping[str, Mapping[str, Mapping]]) -> tuple[dict[str, float], str]:
    """:data:`PLANNER_RULE` on a :func:`seed_table`: each planner's mean of its figures' means, and the best."""
    missing = {p: sorted(set(SEED_FIGURES) - set(f)) for p, f in table.items() if set(SEED_FIGURES) - set(f)}
    if missing:
        raise ValueError(f"planners without a figure the rule needs (no scenes of that setting): {missing}")
    return best_mean({p: [f[k]["mean"] for k in SEED_FIGURES] for p, f in table.items()})


@dataclass(frozen=True)
class OpeningChoice:
    """Per opening scale its figures (the simulation's, then the cell's if given) and their mean; the chosen one."""

    figures: dict[float, tuple[float, ...]]
    means: dict[float, float]
    chosen: float


def choose_opening(sim: Mapping[str | float, Mapping[str, float]],
                   cell: Mapping[str | float, Mapping[str, float]] | None = None) -> OpeningChoice:
    """The opening scale with the best mean of :data:`SIM_OPENING_FIGURES` (``sim``: a sweep's rows, keyed by
    the scale, as a number or text) and, with ``cell``, the cell's :data:`CELL_OPENING_FIGURE` (keys matched by
    value: ``"1"`` is ``"1.0"``).  Raises ``KeyError`` naming a scale of ``sim`` that ``cell`` lacks."""
    figures: dict[float, tuple[float, ...]] = {}
    for k, row in sim.items():
        parts = tuple(row[f] for f in SIM_OPENING_FIGURES)
        if cell is not None:
            key = next((c for c in cell if float(c) == float(k)), None)
            if key is None:
                raise KeyError(k)
            parts += (cell[key][CELL_OPENING_FIGURE],)
        figures[float(k)] = parts
    means, chosen = best_mean(figures)
    return OpeningChoice(figures, means, chosen)
