"""Success rates of ``sim evaluate`` runs, per planner over seeds: mean, s.d. and the per-seed figures.

Each RUN folder holds a ``results.json`` of one seed (``sim evaluate --out RUN``); a planner's rows are its
runs in the order given (:func:`sim.choice.seed_table`).  ``--choose``: also the planner with the best mean of
single-object and clutter attempt success (:func:`sim.choice.choose_planner`, the rule that chose v4's opening
scale and multi-grasp v7, on validation runs only).

Usage: python scripts/sim_table.py RUN... --out table.json [--choose]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from sim.choice import PLANNER_RULE, choose_planner, seed_table
from sim.defaults import RESULTS


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", type=Path, nargs="+")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--choose", action="store_true")
    args = ap.parse_args()
    results = [json.loads((run / RESULTS).read_text()) for run in args.runs]
    out: dict = {"runs": [str(r) for r in args.runs], "planners": seed_table(results)}
    if args.choose:
        out["rule"] = PLANNER_RULE
        out["rule_means"], out["chosen"] = choose_planner(out["planners"])
    args.out.write_text(json.dumps(out, indent=1) + "\n")
    for planner, figures in out["planners"].items():
        cells = (f"{k} {v['mean']:.3f} ± {v['stdev']:.3f} {[round(x, 3) for x in v['per_seed']]}"
                 for k, v in figures.items())
        print(f"{planner:<16}", "  ".join(cells))
    if args.choose:
        print("chosen:", out["chosen"])


if __name__ == "__main__":
    main()
