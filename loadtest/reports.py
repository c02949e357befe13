"""How the benchmark and load-test reports record paths (relative to the repository when inside it), and
their contact sheets.

A report committed under ``results/`` must not carry this machine's absolute paths (a reader's checkout
has none of them); a path outside the repository is kept as given.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]


def report_path(path: str | Path) -> str:
    """``path`` relative to the repository root when it lies inside it, else as given."""
    p = Path(path)
    try:
        return p.resolve().relative_to(REPO).as_posix()
    except ValueError:
        return str(path)


def report_args(args: argparse.Namespace | object) -> dict[str, str]:
    """A run's arguments as strings for its report, paths made relative by :func:`report_path`."""
    return {k: report_path(v) if isinstance(v, Path) else str(v) for k, v in vars(args).items()}


def write_sheet(tiles: list[np.ndarray], path: Path, columns: int) -> None:
    """Equal-sized BGR tiles in rows of ``columns`` (the last row padded black) as one image at ``path``."""
    import cv2

    rows = [tiles[k : k + columns] for k in range(0, len(tiles), columns)]
    rows[-1] += [np.zeros_like(tiles[0])] * (columns - len(rows[-1]))
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), np.concatenate([np.concatenate(r, 1) for r in rows], 0))
