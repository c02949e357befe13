"""Refresh ``results/<benchmark>/index.csv``: one row per committed report, with the date and commit that last
wrote it.

``python scripts/results_index.py [--check] [RESULTS_DIR]`` (default ``results``, inside a git checkout). Rows
keep the ``measures``, ``model`` and ``command`` written by hand; a report without a row gets one (its
``command`` from the report's own ``command`` field when it has one); a row whose file is gone is dropped.
``date`` and ``commit`` come from ``git log`` with renames followed, so moving a report is not writing it.
``--check`` writes nothing and exits 1 when an index is not what a refresh would write.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import subprocess
import sys
from pathlib import Path

FIELDS = ("file", "measures", "model", "command", "date", "commit")
INDEX = "index.csv"
COMMIT_MARK = "@"
PURE_RENAME = "R100"


def _git(repo: Path, *args: str) -> str:
    return subprocess.run(["git", *args], cwd=repo, capture_output=True, text=True, check=True).stdout


def last_writes(repo: Path) -> dict[str, tuple[str, str]]:
    """Each tracked path -> (date, short commit) of the newest commit that changed its content."""
    log = _git(repo, "log", "-M", "--name-status", f"--format={COMMIT_MARK}%h %as")
    writes: dict[str, tuple[str, str]] = {}
    now_at: dict[str, str] = {}  # a path in an older commit -> where that file is today
    commit = ("", "")
    for line in log.splitlines():
        if line.startswith(COMMIT_MARK):
            short, date = line[1:].split(" ")
            commit = (date, short)
        elif line.strip():
            status, *paths = line.split("\t")
            today = now_at.get(paths[-1], paths[-1])
            if status.startswith("R"):
                now_at[paths[0]] = today
            if status != PURE_RENAME and status[0] in "AMR":
                writes.setdefault(today, commit)
    return writes


def _recorded_command(report: Path) -> str:
    """The ``command`` a JSON report recorded about itself, or ""."""
    if report.suffix != ".json":
        return ""
    try:
        command = json.loads(report.read_text()).get("command", "")
    except (ValueError, AttributeError):
        return ""
    return " ".join(map(str, command)) if isinstance(command, list) else str(command)


def index_rows(repo: Path, folder: Path, writes: dict[str, tuple[str, str]]) -> list[dict[str, str]]:
    """The rows a refresh writes for one benchmark folder."""
    old = {}
    if (folder / INDEX).exists():
        old = {row["file"]: row for row in csv.DictReader(io.StringIO((folder / INDEX).read_text()))}
    tracked = _git(repo, "ls-files", "--", str(folder.relative_to(repo))).splitlines()
    rows = []
    for path in sorted(tracked):
        rel = str(Path(path).relative_to(folder.relative_to(repo)))
        if rel == INDEX or not (repo / path).is_file():
            continue
        row = {k: old.get(rel, {}).get(k) or "" for k in FIELDS}
        row["file"] = rel
        row["command"] = row["command"] or _recorded_command(repo / path)
        row["date"], row["commit"] = writes.get(path, ("", ""))
        rows.append(row)
    return rows


def render(rows: list[dict[str, str]]) -> str:
    out = io.StringIO()
    writer = csv.DictWriter(out, fieldnames=FIELDS, lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    return out.getvalue()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("results", nargs="?", default="results", type=Path)
    parser.add_argument("--check", action="store_true", help="write nothing; exit 1 when an index is stale")
    args = parser.parse_args(argv)
    results = args.results.resolve()
    repo = Path(_git(results, "rev-parse", "--show-toplevel").strip())
    writes, stale = last_writes(repo), []
    for folder in sorted(p for p in results.iterdir() if p.is_dir()):
        text = render(index_rows(repo, folder, writes))
        if text.count("\n") <= 1:
            continue  # nothing committed there yet
        current = (folder / INDEX).read_text() if (folder / INDEX).exists() else ""
        if current != text:
            stale.append(folder.name)
            if not args.check:
                (folder / INDEX).write_text(text)
    print(("stale: " if args.check else "refreshed: ") + (", ".join(stale) or "none"))
    return 1 if args.check and stale else 0


if __name__ == "__main__":
    sys.exit(main())
