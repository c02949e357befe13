"""Success rates of ``sim evaluate`` runs, per planner over seeds: mean, s.d. and the per-seed figures.

Each RUN folder holds a ``results.json`` of one seed (``sim evaluate --out RUN``); a planner's rows are its
runs in the order given.  ``--choose``: also the planner with the best mean of single-object and clutter
attempt success (the rule that chose v4's opening scale and multi-grasp v7, on validation runs only).

Usage: python scripts/sim_table.py RUN... --out table.json [--choose]
"""

from __future__ import annotations

import argparse
import json
import statistics
from pathlib import Path

FIGURES = {"single_success": ("single", "success_rate"), "clutter_attempt_success": ("clutter", "attempt_success_rate")}


def table(runs: list[Path]) -> dict:
    """{planner: {figure: {per_seed, seeds, mean, stdev}}} from the runs' results.json."""
    rows: dict = {}
    for run in runs:
        res = json.loads((run / "results.json").read_text())
        for planner in res["single"]:
            for figure, (part, key) in FIGURES.items():
                if res[part][planner][key] is None:  # a run without scenes of that setting
                    continue
                row = rows.setdefault(planner, {}).setdefault(figure, {"per_seed": [], "seeds": []})
                row["per_seed"].append(res[part][planner][key])
                row["seeds"].append(res["config"]["seed"])
    for figures in rows.values():
        for row in figures.values():
            row["mean"] = statistics.mean(row["per_seed"])
            row["stdev"] = statistics.stdev(row["per_seed"]) if len(row["per_seed"]) > 1 else 0.0
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", type=Path, nargs="+")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--choose", action="store_true")
    args = ap.parse_args()
    out: dict = {"runs": [str(r) for r in args.runs], "planners": table(args.runs)}
    if args.choose:
        means = {p: statistics.mean(f[k]["mean"] for k in FIGURES) for p, f in out["planners"].items()}
        out["rule"] = "best mean of single-object and clutter attempt success, over the runs' seeds"
        out["rule_means"], out["chosen"] = means, max(means, key=means.get)
    args.out.write_text(json.dumps(out, indent=1) + "\n")
    for planner, figures in out["planners"].items():
        cells = (f"{k} {v['mean']:.3f} ± {v['stdev']:.3f} {[round(x, 3) for x in v['per_seed']]}"
                 for k, v in figures.items())
        print(f"{planner:<16}", "  ".join(cells))
    if args.choose:
        print("chosen:", out["chosen"])


if __name__ == "__main__":
    main()
