"""scripts/results_index.py: each benchmark folder's index.csv from a real git history (renames followed)."""

from __future__ import annotations

import csv
import json
import runpy
import subprocess
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "results_index.py"
index = runpy.run_path(str(SCRIPT))


def _git(repo: Path, *args: str) -> str:
    return subprocess.run(["git", "-c", "user.name=t", "-c", "user.email=t@t", *args], cwd=repo, check=True,
                          capture_output=True, text=True).stdout.strip()


def _commit(repo: Path, message: str) -> str:
    _git(repo, "add", "-A")
    _git(repo, "commit", "-q", "-m", message)
    return _git(repo, "rev-parse", "--short", "HEAD")


def _rows(folder: Path) -> dict[str, dict[str, str]]:
    return {row["file"]: row for row in csv.DictReader((folder / "index.csv").open())}


def test_rows_follow_the_files_and_their_last_writes(tmp_path):
    repo, bench = tmp_path, tmp_path / "results" / "bench"
    _git(repo, "init", "-q")
    bench.mkdir(parents=True)
    (bench / "a.json").write_text(json.dumps({"command": ["python", "make_a.py", "--out", "a.json"], "p99": 1}))
    (bench / "b.png").write_bytes(b"first")
    (bench / "gone.json").write_text("{}")
    first = _commit(repo, "reports")
    (repo / "results" / "empty").mkdir()  # a folder with nothing committed gets no index

    assert index["main"]([str(repo / "results")]) == 0
    rows = _rows(bench)
    assert sorted(rows) == ["a.json", "b.png", "gone.json"] and not (repo / "results" / "empty" / "index.csv").exists()
    assert rows["a.json"]["command"] == "python make_a.py --out a.json" and rows["a.json"]["commit"] == first
    assert rows["b.png"]["command"] == "" and rows["b.png"]["date"]

    rows["b.png"]["measures"] = "a figure"  # written by hand: a refresh keeps it
    with (bench / "index.csv").open("w", newline="") as out:
        writer = csv.DictWriter(out, fieldnames=index["FIELDS"], lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows.values())
    (bench / "sub").mkdir()
    _git(repo, "mv", "results/bench/a.json", "results/bench/sub/a.json")
    _git(repo, "rm", "-q", "results/bench/gone.json")
    moved = _commit(repo, "move a, drop gone")
    (bench / "b.png").write_bytes(b"second")
    rewritten = _commit(repo, "b again")

    assert index["main"](["--check", str(repo / "results")]) == 1  # stale, and --check writes nothing
    assert "gone.json" in _rows(bench)
    assert index["main"]([str(repo / "results")]) == 0
    rows = _rows(bench)
    assert sorted(rows) == ["b.png", "sub/a.json"]
    assert rows["sub/a.json"]["commit"] == first != moved  # a move is not a write
    assert rows["b.png"]["commit"] == rewritten and rows["b.png"]["measures"] == "a figure"
    assert index["main"](["--check", str(repo / "results")]) == 0
