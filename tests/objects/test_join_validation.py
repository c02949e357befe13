"""scripts/join_validation.py: the threshold report slimmed, and the two validation reports joined."""

from __future__ import annotations

import json
import runpy
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[2] / "scripts" / "join_validation.py"


def _report(scenes: str, first: int, n: int, chosen: bool) -> dict:
    physical = {"map50": 0.9, **({"chosen_thresholds": {"file": 0.5}} if chosen else {})}
    rows = [{"scene": first + i, "in_view": ["file"], "detections": {"physical": [["file", 0.7, 0, 0, 9, 9]]}}
            for i in range(n)]
    return {"scenes": scenes, "framings": {"physical": physical}, "rows": rows}


def test_slim_report_and_joined_frames(tmp_path):
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    a.write_text(json.dumps(_report("first", 50000, 2, chosen=True)))
    b.write_text(json.dumps(_report("second", 50600, 3, chosen=False)))
    main = runpy.run_path(str(SCRIPT))["main"]
    main([str(a), str(b), "--slim", str(tmp_path / "slim.json"), "--out", str(tmp_path / "all.json")])
    slim, joined = (json.loads((tmp_path / f).read_text()) for f in ("slim.json", "all.json"))
    assert [r["scene"] for r in slim["rows"]] == [50000, 50001] and all("detections" not in r for r in slim["rows"])
    assert slim["framings"]["physical"]["chosen_thresholds"] == {"file": 0.5}
    assert [r["scene"] for r in joined["rows"]] == [50000, 50001, 50600, 50601, 50602]
    assert joined["scenes"] == "first; second" and all("detections" in r for r in joined["rows"])
    with pytest.raises(SystemExit, match="--choose"):  # the reports in the wrong order
        main([str(b), str(a), "--slim", str(tmp_path / "x.json"), "--out", str(tmp_path / "y.json")])
