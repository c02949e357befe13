"""Text commands for the case study: ``"give me the pliers"`` -> the detector class ``"pliers"``.

A command is lower-cased, stripped of punctuation and politeness, and
searched for a tool name: a class the detector knows (``GET /objects``) or one
of its synonyms (:data:`SYNONYMS`, longest phrase first, plurals folded).
Unknown words give :class:`UnknownToolError` whose message names what was
asked and the tools that can be fetched; no motion follows.
"""

from __future__ import annotations

import re
from collections.abc import Iterable
from dataclasses import dataclass

__all__ = [
    "ADDRESS",
    "DETERMINERS",
    "POLITENESS",
    "REQUESTS",
    "SYNONYMS",
    "TAILS",
    "ParsedCommand",
    "UnknownToolError",
    "parse_command",
]

SYNONYMS: dict[str, tuple[str, ...]] = {
    "hammer": ("claw hammer", "mallet", "sledge"),
    "screwdriver": ("screw driver", "driver", "phillips", "flathead", "flat head", "turnscrew"),
    "wrench": ("adjustable wrench", "adjustable spanner", "monkey wrench", "crescent wrench", "crescent", "shifter"),
    "pliers": ("plier", "pincers", "pliers", "needle nose", "cutters"),
    "spanner": ("combination spanner", "combination wrench", "open end wrench", "ring spanner", "box wrench"),
    "file": ("metal file", "rasp", "hand file"),
}
# The spoken shape of a command, [address] [politeness] [request] [determiner] TOOL [tail], for the voice
# grammar (robot.voice); the parser skips their words (FILLER) when it names what was asked.
ADDRESS = ("hey robot", "hey baxter", "robot", "baxter")
POLITENESS = ("please", "could you", "can you", "would you", "could you please", "can you please")
REQUESTS = (
    "give me", "hand me", "pass me", "bring me", "fetch", "fetch me", "get", "get me", "pick up", "grab", "take",
    "find", "find me", "i need", "i want", "let me have", "can i have", "i would like",
)
DETERMINERS = ("the", "a", "an", "my", "that", "this", "some")
TAILS = ("please", "now", "over here", "for me", "for us", "to me", "here")
TYPED_ONLY = ("pls", "and", "it")  # words skipped in typed commands only
FILLER = frozenset(
    w for phrase in (*ADDRESS, *POLITENESS, *REQUESTS, *DETERMINERS, *TAILS, *TYPED_ONLY) for w in phrase.split()
)
_WORD = re.compile(r"[a-z0-9]+")


class UnknownToolError(ValueError):
    """The command names no tool the detector knows."""

    def __init__(self, text: str, asked: str, classes: Iterable[str]) -> None:
        self.text, self.asked, self.classes = text, asked, tuple(classes)
        known = ", ".join(self.classes) or "nothing (no detector classes)"
        head = f"I don't know {asked!r}" if asked else f"{text!r} names no tool"
        super().__init__(f"{head}; I can fetch: {known}")


@dataclass(frozen=True)
class ParsedCommand:
    """A parsed command: the detector ``cls`` to pick and the phrase that named it."""

    cls: str
    phrase: str
    text: str


def _singular(word: str) -> str:
    if word.endswith("ies") and len(word) > 4:
        return word[:-3] + "y"
    if word.endswith(("ches", "shes", "xes", "sses")):
        return word[:-2]
    if word.endswith("s") and not word.endswith(("ss", "pliers")) and len(word) > 3:
        return word[:-1]
    return word


def _words(text: str) -> list[str]:
    return [_singular(w) for w in _WORD.findall(text.lower())]


def phrase_table(classes: Iterable[str], synonyms: dict[str, tuple[str, ...]] | None = None) -> dict[tuple, str]:
    """Word tuples -> class, for the classes the detector knows (class names and their synonyms)."""
    synonyms = SYNONYMS if synonyms is None else synonyms
    table: dict[tuple, str] = {}
    for c in classes:
        for phrase in (c, c.replace("_", " "), *synonyms.get(c, ())):
            table.setdefault(tuple(_words(phrase)), c)
    return table


def parse_command(
    text: str, classes: Iterable[str], synonyms: dict[str, tuple[str, ...]] | None = None
) -> ParsedCommand:
    """The tool class a command asks for; :class:`UnknownToolError` when it names none the detector knows."""
    classes = tuple(classes)
    table = phrase_table(classes, synonyms)
    words = _words(text)
    longest = max((len(k) for k in table), default=0)
    for n in range(longest, 0, -1):  # longest phrase first: "adjustable spanner" before "spanner"
        for i in range(len(words) - n + 1):
            key = tuple(words[i : i + n])
            if key in table:
                return ParsedCommand(table[key], " ".join(key), text)
    asked = " ".join(w for w in _WORD.findall(text.lower()) if w not in FILLER)
    raise UnknownToolError(text, asked, classes)
