"""The opening scale to ship: the K with the best mean of validation single-object success, clutter attempt
success (scripts/opening_sweep.py) and simulated-cell lifts (scripts/opening_sweep_cell.sh), by
:func:`sim.choice.choose_opening`.

Usage: python scripts/opening_choice.py SWEEP_DIR/sweep.json CELL_DIR/cell.json   -> prints a table, then K
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from sim.choice import choose_opening


def main() -> None:
    sweep, cell = Path(sys.argv[1]), Path(sys.argv[2])
    try:
        choice = choose_opening(json.loads(sweep.read_text())["rows"], json.loads(cell.read_text()))
    except KeyError as exc:
        raise SystemExit(f"opening scale {exc.args[0]} is in {sweep} but not in {cell}") from None
    for k, (single, clutter, lifted) in choice.figures.items():
        print(f"x{k:g}: sim single {single:.3f}, sim clutter attempts {clutter:.3f}, "
              f"cell lifted {lifted:.3f} -> mean {choice.means[k]:.3f}")
    print(f"{choice.chosen:g}")


if __name__ == "__main__":
    main()
