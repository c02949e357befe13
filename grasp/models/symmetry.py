"""The eight symmetries of the square input, shared by the nets that average over them.

A symmetry is a word in ``h`` (mirror left-right), ``v`` (mirror top-bottom) and ``t`` (transpose: x <-> y),
applied left to right; each generator is its own inverse. The camera looks straight down, the tool detector is
trained with all eight and the grasp nets with every rotation, so every view is a valid look at the table; a
net averaged over them (``SymmetryAveraged`` in :mod:`grasp.models.objdet` and :mod:`grasp.models.multigrasp`)
scores a frame and its mirror images alike.
"""

from __future__ import annotations

import torch

SYMMETRIES = ("", "h", "v", "hv", "t", "th", "tv", "thv")
GENERATORS = ("h", "v", "t")


def apply_op(x: torch.Tensor, op: str) -> torch.Tensor:
    """One generator on the last two (row, column) axes of ``x``."""
    if op == "h":
        return x.flip(-1)
    if op == "v":
        return x.flip(-2)
    if op == "t":
        return x.transpose(-1, -2)
    raise ValueError(f"unknown symmetry generator {op!r}; choose from {GENERATORS}")


def transform(x: torch.Tensor, word: str) -> torch.Tensor:
    """``x`` (..., H, W) under the symmetry ``word`` (its generators applied left to right)."""
    for op in word:
        x = apply_op(x, op)
    return x


def check_symmetries(symmetries: tuple[str, ...]) -> tuple[str, ...]:
    """``symmetries`` as a tuple; ValueError unless it is a non-empty subset of :data:`SYMMETRIES`."""
    unknown = [w for w in symmetries if w not in SYMMETRIES]
    if not symmetries or unknown:
        raise ValueError(f"symmetries must be a non-empty subset of {SYMMETRIES}, got {symmetries}")
    return tuple(symmetries)


def parse_symmetries(text: str) -> tuple[str, ...]:
    """A CLI's ``--symmetries``: 'all', or comma-separated words; the identity is always included."""
    if text.strip() == "all":
        return SYMMETRIES
    return check_symmetries(("", *(w.strip() for w in text.split(",") if w.strip())))
