"""Join two ``loadtest/tools_cell_detect.py --detections`` reports of validation scenes into one.

The first report (the scenes the thresholds are chosen on, run with ``--choose``) is also written without its
per-frame detections as the committed validation report (``--slim``); the joined report, its frames followed by
the second's, is what ``scripts/edge_margin.py`` reads to count recall and false "found" on the second part.

``python scripts/join_validation.py runs/objdet6/validation-a.json runs/objdet6/validation-b.json
--slim results/objects/detector-v6-cell-validation.json --out runs/objdet6/validation-1200.json``
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def join(chosen_on: dict, fresh: dict) -> dict:
    """The first report with the second's scenes and frames appended."""
    scenes = f"{chosen_on['scenes']}; {fresh['scenes']}"
    return {**chosen_on, "scenes": scenes, "rows": chosen_on["rows"] + fresh["rows"]}


def slim(report: dict) -> dict:
    """The report without each frame's detections (the committed size)."""
    return {**report, "rows": [{k: v for k, v in r.items() if k != "detections"} for r in report["rows"]]}


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("chosen_on", type=Path, help="the report run with --choose")
    ap.add_argument("fresh", type=Path, help="the report of the scenes the choice is checked on")
    ap.add_argument("--slim", type=Path, required=True, help="write the first report without detections here")
    ap.add_argument("--out", type=Path, required=True, help="write the joined report here")
    args = ap.parse_args(argv)
    a, b = (json.loads(p.read_text()) for p in (args.chosen_on, args.fresh))
    if "chosen_thresholds" not in a["framings"]["physical"]:
        raise SystemExit(f"join_validation: {args.chosen_on} was not run with --choose")
    args.slim.write_text(json.dumps(slim(a), indent=1))
    args.out.write_text(json.dumps(join(a, b)))


if __name__ == "__main__":
    main()
