"""The opening scale to ship: the K with the best mean of validation single-object success, clutter attempt
success (scripts/opening_sweep.py) and simulated-cell lifts (scripts/opening_sweep_cell.sh).

Usage: python scripts/opening_choice.py SWEEP_DIR/sweep.json CELL_DIR/cell.json   -> prints a table, then K
"""

from __future__ import annotations

import json
import sys
from pathlib import Path


def main() -> None:
    sim = json.loads(Path(sys.argv[1]).read_text())["rows"]
    cell = json.loads(Path(sys.argv[2]).read_text())
    rows = {}
    for k, r in sim.items():
        key = next((c for c in cell if float(c) == float(k)), None)
        if key is None:
            raise SystemExit(f"opening scale {k} is in {sys.argv[1]} but not in {sys.argv[2]}")
        parts = (r["single"], r["clutter_attempts"], cell[key]["lifted"])
        rows[float(k)] = sum(parts) / 3
        print(f"x{float(k):g}: sim single {parts[0]:.3f}, sim clutter attempts {parts[1]:.3f}, "
              f"cell lifted {parts[2]:.3f} -> mean {rows[float(k)]:.3f}")
    print(f"{max(rows, key=rows.get):g}")


if __name__ == "__main__":
    main()
