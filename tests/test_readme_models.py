"""scripts/readme_models.py: the README's models table is the model store's manifest, row for row."""

from __future__ import annotations

import json
import runpy
import shutil
from pathlib import Path

from grasp import manifest

REPO = Path(__file__).resolve().parents[1]
readme_models = runpy.run_path(str(REPO / "scripts" / "readme_models.py"))


def test_the_readme_shows_the_shipped_manifest():
    assert readme_models["main"](["--check", str(REPO / "README.md")]) == 0


def test_a_newly_shipped_model_makes_the_table_stale_until_written(tmp_path):
    store = tmp_path / "models"
    shutil.copytree(REPO / "models", store, ignore=shutil.ignore_patterns("*.onnx", "*.pt"))
    data = json.loads((store / manifest.MANIFEST_NAME).read_text())
    data["models"].append({"name": "multigrasp-v9", "role": "grasp", "alias": "multi-nine",
                           "file": "multigrasp-v9.onnx", "version": "9", "recipe": "recipes/multigrasp-avg.yaml",
                           "source_commit": "0" * 40,
                           "figures": {"cornell_validation_top1": "90.0 %", "a_new_figure": "1.5"}})
    (store / manifest.MANIFEST_NAME).write_text(json.dumps(data))
    named = [e["file"] for e in data["models"]] + [e.get("checkpoint") for e in data["models"]]
    for name in filter(None, named + [c["file"] for c in data["checkpoints"]]):
        (store / name).parent.mkdir(parents=True, exist_ok=True)
        (store / name).touch()  # load() wants every named file present; their content is not read
    readme = tmp_path / "README.md"
    shutil.copy(REPO / "README.md", readme)
    args = ["--models", str(store)]

    assert readme_models["main"](["--check", str(readme), *args]) == 1
    assert readme_models["main"](["--write", str(readme), *args]) == 0
    assert readme_models["main"](["--check", str(readme), *args]) == 0
    row = next(line for line in readme.read_text().splitlines() if line.startswith("| `multigrasp-v9`"))
    assert row == ("| `multigrasp-v9` | `multi-nine` | grasp | 9 | Cornell validation top-1 90.0 %; a new figure 1.5 "
                   "| `recipes/multigrasp-avg.yaml` |")
    assert readme.read_text().replace(row + "\n", "") == (REPO / "README.md").read_text()  # nothing else changed
