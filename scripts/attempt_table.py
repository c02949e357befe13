"""Successes by the attempt that made them, from ``robot pick --sim`` reports made with ``--attempts N``.

Each report's per-trial records keep every attempt (``attempts``, when there was more than one); this counts,
per report set, the trials that succeeded within 1, 2, ... N attempts and how often each attempt was made.
A success is ``lifted`` (single objects) or ``delivered`` (a requested tool; absent-tool trials are skipped).

``python scripts/attempt_table.py OUT.json NAME=REPORT.json[,REPORT.json...] ...``
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

SUCCESS = ("lifted", "delivered")


def within(reports: list[dict]) -> dict:
    """Trials, attempts made per trial, and successes within k attempts (k = 1 .. the most attempts made)."""
    records = [r for rep in reports for r in rep["records"] if r.get("present", True)]
    tries = [r.get("attempts", [r]) for r in records]
    most = max((len(t) for t in tries), default=1)
    first_success = [next((k for k, a in enumerate(t, 1) if a["outcome"] in SUCCESS), None) for t in tries]
    return {
        "trials": len(records),
        "attempts_allowed": max(rep.get("attempts", 1) for rep in reports),
        "trials_with_k_attempts": {k: sum(len(t) >= k for t in tries) for k in range(1, most + 1)},
        "successes_within_k": {k: sum(s is not None and s <= k for s in first_success) for k in range(1, most + 1)},
    }


def main(argv: list[str] | None = None) -> None:
    args = argv or sys.argv[1:]
    out: dict = {}
    for spec in args[1:]:
        name, paths = spec.split("=", 1)
        out[name] = within([json.loads(Path(p).read_text()) for p in paths.split(",")])
        print(name, json.dumps(out[name]))
    Path(args[0]).write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
