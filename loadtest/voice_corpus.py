"""The spoken-command corpus and benchmark of :mod:`robot.voice`: commands for the six tools, out-of-grammar
sentences (near misses, other tools, chit-chat) and silences, spoken by espeak-ng voices with noise mixed in
by sox at several SNRs, in two splits: VALIDATION (the confidence threshold is chosen there, the lowest with
no false accept) and HELD-OUT (other voices, speeds, phrasings, words and noise seeds; the figures reported).

    python -m loadtest.voice_corpus [--out results/voice/report.json] [--work runs/voice]
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import statistics
import sys
import time
from dataclasses import asdict
from pathlib import Path

from loadtest.reports import report_args
from loadtest.voice_audio import MISSING, Take, missing_tools, silence, speak
from robot.commands import SYNONYMS, UnknownToolError, parse_command
from robot.voice import SAMPLE_RATE, Recogniser, read_wav

TOOLS = tuple(SYNONYMS)  # the six tools the detector knows
SNRS_DB: tuple[float | None, ...] = (None, 20.0, 10.0)  # None: clean
THRESHOLD_MARGIN = 0.05  # nats per frame above the best-scoring false accept on validation
PERCENTILE_95 = 0.95


# Each split's recordings, side by side: HELD-OUT has other voices and speeds, phrasings, words and noise
VALIDATION, HELDOUT = "validation", "held-out"
VOICES = {  # espeak-ng voice+variant, words per minute
    VALIDATION: (("en-us", 150), ("en-gb+f3", 170), ("en-us+m3", 135)),
    HELDOUT: (("en-gb-x-rp+m7", 160), ("en-029+f2", 145), ("en-us-nyc+m1", 180)),
}
PHRASINGS = {  # "{tool}" is replaced
    VALIDATION: ("give me the {tool}", "please hand me the {tool}", "bring me a {tool}",
                 "could you pass me the {tool}", "{tool}"),
    HELDOUT: ("hey robot fetch me the {tool}", "i need the {tool} please", "can you get me the {tool}",
              "grab the {tool} now", "pick up the {tool}"),
}
NEAR_MISSES = {  # words that sound like a tool
    VALIDATION: ("hammock", "spinner", "planner", "players", "trench", "style", "banner", "hamster", "driveway"),
    HELDOUT: ("hamper", "scanner", "flyers", "bench", "smile", "manner", "rancher", "pillars", "fender"),
}
OTHER_TOOLS = {  # tools the detector does not know
    VALIDATION: ("saw", "drill", "chisel", "tape measure", "knife", "clamp"),
    HELDOUT: ("level", "scissors", "ruler", "crowbar", "axe", "sander"),
}
CHAT = {  # sentences naming nothing
    VALIDATION: ("what time is it", "hello how are you", "the weather is nice today", "thank you very much",
                 "stop", "turn left", "open the door", "good morning", "can you hear me", "I am going home",
                 "where is the kitchen", "play some music"),
    HELDOUT: ("see you tomorrow", "what is your name", "it is very cold in here", "thanks a lot", "wait",
              "go back", "close the window", "good night", "are you listening", "the meeting is at noon",
              "how far is the station", "turn on the lights"),
}
NOISES = {VALIDATION: ("whitenoise", "pinknoise"), HELDOUT: ("whitenoise", "brownnoise")}  # sox synth types
SEEDS = {VALIDATION: 0, HELDOUT: 1}
FRAMES = ("give me the {w}", "hand me a {w}", "bring me the {w}")  # how an out-of-grammar word is asked for


def _out_of_grammar(split: str) -> list[str]:
    """The split's out-of-grammar sentences; each checked to name no tool for the text parser either."""
    asked = [f.format(w=w) for w in (*NEAR_MISSES[split], *OTHER_TOOLS[split]) for f in FRAMES]
    sentences = [*asked, *CHAT[split]]
    for s in sentences:
        try:
            raise ValueError(f"{s!r} names {parse_command(s, TOOLS).cls}: not out of grammar")
        except UnknownToolError:
            pass
    return sentences


def takes(split: str) -> list[tuple[str, str | None, Take]]:
    """(kind, expected tool, take) of every recording with speech: in-grammar commands at every SNR and
    voice, out-of-grammar sentences at every SNR with the voices in turn."""
    out = []
    seeds = itertools.count(SEEDS[split] * 100_000)
    noises = itertools.cycle(NOISES[split])
    for tool, phrasing, (voice, speed), snr in itertools.product(TOOLS, PHRASINGS[split], VOICES[split], SNRS_DB):
        out.append(("command", tool, Take(phrasing.format(tool=tool), voice, speed, snr, next(noises), next(seeds))))
    voices = itertools.cycle(VOICES[split])
    for sentence, snr in itertools.product(_out_of_grammar(split), SNRS_DB):
        voice, speed = next(voices)
        out.append(("out-of-grammar", None, Take(sentence, voice, speed, snr, next(noises), next(seeds))))
    return out


SILENCES = ((1.0, None, 0.0), (2.0, None, 0.0), (1.5, "whitenoise", 0.003), (1.5, "whitenoise", 0.01),
            (2.0, "pinknoise", 0.003), (2.0, "pinknoise", 0.01), (1.0, "brownnoise", 0.01), (3.0, "brownnoise", 0.03))


def record(split: str, work: Path) -> list[dict]:
    """Make the split's recordings under ``work`` (kept when already there): one row each."""
    work.mkdir(parents=True, exist_ok=True)
    rows = []
    for i, (kind, tool, take) in enumerate(takes(split)):
        path = work / f"{i:04d}.wav"
        if not path.exists():
            speak(take, path)
        rows.append({"kind": kind, "expected": tool, "path": path, **asdict(take)})
    for j, (seconds, noise, level) in enumerate(SILENCES * 2):  # twice: each noise at two seeds
        path = work / f"silence-{j:02d}.wav"
        if not path.exists():
            silence(path, seconds, noise, level, seed=SEEDS[split] * 100 + j)
        rows.append({"kind": "silence", "expected": None, "path": path, "text": "", "noise": noise, "level": level})
    return rows


def decode(rows: list[dict], recogniser: Recogniser) -> None:
    """Add what the recogniser heard (before any threshold) to each row."""
    for row in rows:
        pcm = read_wav(row.pop("path"))
        heard = recogniser.hear(pcm)
        row.update(heard=heard.text, tool=heard.tool, confidence=heard.to_json()["confidence"], decode_s=heard.decode_s,
                   audio_s=len(pcm) / SAMPLE_RATE, trailing_s=len(pcm) / SAMPLE_RATE - heard.speech_end_s)


def _confidence(row: dict) -> float:
    return -math.inf if row["confidence"] is None else row["confidence"]


def choose_threshold(rows: list[dict]) -> float:
    """The lowest confidence to accept with no wrong motion on ``rows`` (validation): no out-of-grammar or
    silent recording naming a tool, no command heard as another tool (THRESHOLD_MARGIN above the best of those)."""
    wrong = [_confidence(r) for r in rows if r["tool"] is not None and r["tool"] != r["expected"]]
    scored = [_confidence(r) for r in rows if r["tool"] is not None]
    return round(max(wrong, default=min(scored, default=0.0) - THRESHOLD_MARGIN) + THRESHOLD_MARGIN, 3)


def _rate(num: int, den: int) -> float | None:
    return round(num / den, 4) if den else None


def summary(rows: list[dict], threshold: float) -> dict:
    """Accuracy per SNR, wrong tools, false accepts, decode times at ``threshold``."""
    def accepted(r: dict) -> str | None:
        return r["tool"] if _confidence(r) >= threshold else None

    out: dict = {"accuracy_by_snr": {}, "wrong_tool_by_snr": {}}
    commands = [r for r in rows if r["kind"] == "command"]
    for snr in SNRS_DB:
        at = [r for r in commands if r["snr_db"] == snr]
        key = "clean" if snr is None else f"{snr:g} dB"
        out["accuracy_by_snr"][key] = _rate(sum(accepted(r) == r["expected"] for r in at), len(at))
        out["wrong_tool_by_snr"][key] = sum(accepted(r) not in (None, r["expected"]) for r in at)
    noisy = [r for r in commands if r["snr_db"] is None or r["snr_db"] >= min(s for s in SNRS_DB if s)]
    out["accuracy_snr_at_least_10_db"] = _rate(sum(accepted(r) == r["expected"] for r in noisy), len(noisy))
    for kind in ("out-of-grammar", "silence"):
        of = [r for r in rows if r["kind"] == kind]
        out[f"{kind}_recordings"] = len(of)
        out[f"{kind}_false_accepts"] = sum(accepted(r) is not None for r in of)
    times = sorted(r["decode_s"] for r in rows)
    out["decode_s"] = {"median": round(statistics.median(times), 4),
                       "p95": round(times[int(PERCENTILE_95 * (len(times) - 1))], 4), "max": round(times[-1], 4)}
    out["commands"] = len(commands)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=Path("results/voice/report.json"))
    ap.add_argument("--work", type=Path, default=Path("runs/voice"), help="where the recordings are made")
    args = ap.parse_args(argv)
    if missing_tools():
        print(f"{MISSING}; missing: {', '.join(missing_tools())}", file=sys.stderr)
        return 2
    recogniser = Recogniser(TOOLS, min_confidence=-math.inf)  # every tool heard; the threshold comes after
    t0 = time.monotonic()
    splits = {}
    for split in (VALIDATION, HELDOUT):
        rows = record(split, args.work / split)
        decode(rows, recogniser)
        splits[split] = rows
        print(f"{split}: {len(rows)} recordings ({time.monotonic() - t0:.0f} s)", file=sys.stderr)
    threshold = choose_threshold(splits[VALIDATION])
    report = {
        "what": "robot.voice on espeak-ng speech with sox noise: the threshold chosen on validation",
        "args": report_args(args),
        "min_confidence": threshold,
        "splits": {name: {"voices": [list(v) for v in VOICES[name]], **summary(rows, threshold)}
                   for name, rows in splits.items()},
        "recordings": {name: rows for name, rows in splits.items()},
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=1, default=lambda v: None) + "\n")
    print(json.dumps({k: v for k, v in report.items() if k != "recordings"}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
