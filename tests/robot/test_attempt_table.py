"""scripts/attempt_table.py: successes by the attempt that made them, from --attempts reports."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[2] / "scripts" / "attempt_table.py"


def _module():
    spec = importlib.util.spec_from_file_location("attempt_table", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_successes_are_counted_at_the_attempt_that_made_them(tmp_path):
    picks = {"attempts": 3, "records": [
        {"outcome": "lifted"},
        {"outcome": "lifted", "attempts": [{"outcome": "dropped"}, {"outcome": "lifted"}]},
        {"outcome": "dropped", "attempts": [{"outcome": "missed"}, {"outcome": "dropped"}, {"outcome": "dropped"}]},
    ]}
    tools = {"attempts": 3, "records": [
        {"present": True, "outcome": "delivered", "attempts": [
            {"outcome": "nothing"}, {"outcome": "nothing"}, {"outcome": "delivered"}]},
        {"present": False, "outcome": "not_found"},
    ]}
    (tmp_path / "p.json").write_text(json.dumps(picks))
    (tmp_path / "t.json").write_text(json.dumps(tools))
    out = tmp_path / "out.json"
    _module().main([str(out), f"picks={tmp_path / 'p.json'}", f"tools={tmp_path / 't.json'}"])
    table = json.loads(out.read_text())
    assert table["picks"]["successes_within_k"] == {"1": 1, "2": 2, "3": 2}
    assert table["picks"]["trials_with_k_attempts"] == {"1": 3, "2": 2, "3": 1}
    assert table["tools"]["trials"] == 1 and table["tools"]["successes_within_k"] == {"1": 0, "2": 0, "3": 1}
