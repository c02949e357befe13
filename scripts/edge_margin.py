"""Would ignoring detections at the frame's border free the spanner's threshold?  (docs/HISTORY.md, "Absent tools")

Reads a ``loadtest/tools_cell_detect.py --detections`` report of validation scenes (each frame's detections,
physical framing) and, per margin, drops every detection whose box comes within that many pixels of the
frame's edge, then applies the no-false-found rule per class
(:func:`grasp.evaluation.detection.per_class_thresholds`) on the scenes before ``--split`` and reports, at
those thresholds, the recall on both parts and the false "found" on the scenes from ``--split`` on.

``python loadtest/tools_cell_detect.py --detector models/objdet-v6.onnx --start 50000 --scenes 1200 --detections
--out runs/edge/validation-1200.json``, then
``python scripts/edge_margin.py runs/edge/validation-1200.json --out results/objects/edge-margin-validation.json``
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from grasp.evaluation.detection import per_class_thresholds

FRAMING = "physical"  # the service's framing of the cell's frames
FRAME_W, FRAME_H = 640, 480  # the cell camera's frame (robot/configs/sim_fixed_camera.yaml)


def _top(row: dict, cls: str, margin: float | None) -> float:
    """The best score of ``cls`` in a frame among detections at least ``margin`` px inside its edge."""
    return max(
        (s for c, s, x0, y0, x1, y1 in row["detections"][FRAMING] if c == cls
         and (margin is None or min(x0, y0, FRAME_W - x1, FRAME_H - y1) > margin)),
        default=0.0,
    )


def measure(rows: list[dict], classes: list[str], split: int, margin: float | None) -> dict:
    """Thresholds chosen on the scenes before ``split``; recall on both parts and false found after it."""
    chosen_on = [r for r in rows if r["scene"] < split]
    fresh = [r for r in rows if r["scene"] >= split]
    absent = {c: [_top(r, c, margin) for r in chosen_on if c not in r["in_view"]] for c in classes}
    thresholds = per_class_thresholds(absent, classes, fallback=1.0)

    def recall(part: list[dict]) -> dict[str, float]:
        return {c: round(sum(_top(r, c, margin) >= thresholds[c] for r in part if c in r["in_view"])
                         / max(1, sum(c in r["in_view"] for r in part)), 3) for c in classes}

    return {
        "margin_px": margin,
        "thresholds": thresholds,
        "recall_chosen_on": recall(chosen_on),
        "recall_fresh": recall(fresh),
        "false_found_fresh": {c: sum(_top(r, c, margin) >= thresholds[c] for r in fresh if c not in r["in_view"])
                              for c in classes},
    }


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("report", type=Path, help="a tools_cell_detect.py report written with --detections")
    ap.add_argument("--split", type=int, default=50600, help="thresholds from scenes before this one")
    ap.add_argument("--margins", default="0,2,5,10,15,20", help="px; the first row is always no margin")
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args(argv)
    report = json.loads(args.report.read_text())
    rows = report["rows"]
    if not rows or "detections" not in rows[0]:
        raise SystemExit(f"{args.report}: no per-frame detections (run tools_cell_detect.py with --detections)")
    classes = list(rows[0]["top"][FRAMING])
    margins = [None] + [float(m) for m in args.margins.split(",") if m]
    out = {"report": str(args.report), "scenes": report["scenes"], "split": args.split,
           "rows": [measure(rows, classes, args.split, m) for m in margins]}
    for r in out["rows"]:
        print(r["margin_px"], r["thresholds"], r["recall_fresh"], r["false_found_fresh"])
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
