"""The voice corpus (loadtest.voice_corpus): its splits differ, its out-of-grammar sentences name no tool, the
threshold is the lowest with no wrong motion on the rows it is given."""

from __future__ import annotations

import math

import pytest

from loadtest.voice_corpus import HELDOUT, SNRS_DB, THRESHOLD_MARGIN, TOOLS, VALIDATION, choose_threshold, summary
from loadtest.voice_corpus import takes as corpus_takes
from robot.commands import UnknownToolError, parse_command


def test_the_splits_share_no_voice_phrasing_or_sentence():
    val, held = corpus_takes(VALIDATION), corpus_takes(HELDOUT)
    assert {(t.voice, t.speed) for *_, t in val}.isdisjoint({(t.voice, t.speed) for *_, t in held})
    assert {t.text for *_, t in val}.isdisjoint({t.text for *_, t in held})
    commands = [t for kind, _, t in val if kind == "command"]
    assert len(commands) >= len(TOOLS) * 5 * 3 * len(SNRS_DB)
    out = [t.text for kind, _, t in held if kind != "command"]
    assert len(out) >= 100
    for text in out:
        with pytest.raises(UnknownToolError):
            parse_command(text, TOOLS)


def _row(kind, expected, tool, confidence, snr=None):
    return {"kind": kind, "expected": expected, "tool": tool, "confidence": confidence, "snr_db": snr,
            "decode_s": 0.1}


def test_the_threshold_is_just_above_the_best_wrong_motion():
    rows = [_row("command", "hammer", "hammer", 0.5), _row("command", "file", "hammer", -0.4),
            _row("out-of-grammar", None, "pliers", -0.2), _row("silence", None, None, None),
            _row("command", "wrench", "wrench", -0.1)]
    threshold = choose_threshold(rows)
    assert threshold == pytest.approx(-0.2 + THRESHOLD_MARGIN)
    s = summary(rows, threshold)
    assert s["out-of-grammar_false_accepts"] == 0 and s["wrong_tool_by_snr"]["clean"] == 0
    assert s["accuracy_by_snr"]["clean"] == pytest.approx(2 / 3, abs=1e-3)  # the hammer and the wrench (-0.1)
    assert math.isfinite(s["decode_s"]["median"])
