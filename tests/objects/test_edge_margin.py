"""scripts/edge_margin.py: detections at the frame's border dropped before the no-false-found thresholds."""

from __future__ import annotations

import json
import runpy
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[2] / "scripts" / "edge_margin.py"


def _row(scene: int, in_view: list[str], detections: list[list]) -> dict:
    top = {c: max((d[1] for d in detections if d[0] == c), default=0.0) for c in ("spanner", "file")}
    return {"scene": scene, "in_view": in_view, "top": {"physical": top}, "detections": {"physical": detections}}


def test_a_confusion_at_the_border_sets_the_threshold_until_the_margin_drops_it(tmp_path):
    rows = [
        # chosen on: a "spanner" 4 px from the left edge where there is none, and a real one in the middle
        _row(1, ["file"], [["spanner", 0.9, 4.0, 200.0, 120.0, 260.0], ["file", 0.8, 300.0, 200.0, 400.0, 260.0]]),
        _row(2, ["spanner"], [["spanner", 0.6, 300.0, 200.0, 400.0, 260.0]]),
        # fresh: a real spanner at 0.7 and an absent one at 0.5
        _row(60001, ["spanner"], [["spanner", 0.7, 300.0, 200.0, 400.0, 260.0]]),
        _row(60002, ["file"], [["spanner", 0.5, 300.0, 200.0, 400.0, 260.0],
                               ["file", 0.9, 100.0, 100.0, 200.0, 160.0]]),
    ]
    report = tmp_path / "report.json"
    report.write_text(json.dumps({"scenes": "test", "rows": rows}))
    out = tmp_path / "out.json"
    runpy.run_path(str(SCRIPT))["main"]([str(report), "--split", "60000", "--margins", "10", "--out", str(out)])
    none, margin = json.loads(out.read_text())["rows"]
    assert none["margin_px"] is None and none["thresholds"]["spanner"] == 0.91
    assert none["recall_fresh"]["spanner"] == 0.0 and none["false_found_fresh"]["spanner"] == 0
    assert margin["margin_px"] == 10.0 and margin["thresholds"]["spanner"] == 0.01  # nothing absent left
    assert margin["recall_fresh"]["spanner"] == 1.0 and margin["false_found_fresh"]["spanner"] == 1
    assert margin["thresholds"]["file"] == 0.01 and margin["recall_chosen_on"]["file"] == 1.0
