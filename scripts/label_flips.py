"""Two labellings of the same generated scenes (sim generate with other fingers): outcomes per tool class, paired.

Usage: python scripts/label_flips.py FULL_DIR OTHER_DIR [OUT.json]   (the same --seed and scene options; the
candidates are the same: multi-grasp v6, docs/HISTORY.md).  Prints a table; writes the counts as JSON.
"""

from __future__ import annotations

import json
import sys
from collections import Counter
from pathlib import Path


def _class_of(scene: dict, target: int) -> str:
    key = next(o["key"] for o in scene["objects"] if o["index"] == target)
    return scene.get("tools", {}).get(key, {}).get("cls", "object")


def compare(full: Path, other: Path) -> dict[str, Counter]:
    """Per class: trials, successes in each labelling, the flips (+1 -> -1, -1 -> +1), and the labelled objects
    with at least one success among their candidates in each (``objects``, ``objects_full``, ``objects_other``)."""
    out: dict[str, Counter] = {}
    for path in sorted(other.glob("pcd*trials.json")):
        stem = path.name.removesuffix("trials.json")
        if not (other / f"{stem}cpos.txt").exists() or not (full / f"{stem}cpos.txt").exists():
            continue
        scene = json.loads((other / f"{stem}scene.json").read_text())
        a, b = (json.loads((d / path.name).read_text()) for d in (full, other))
        if [t["rect"] for t in a] != [t["rect"] for t in b]:
            raise SystemExit(f"{stem}: the candidates differ; were both made with the same seed and options?")
        for target in {t["target"] for t in a}:
            c = out.setdefault(_class_of(scene, target), Counter())
            c["objects"] += 1
            c["objects_full"] += any(t["success"] for t in a if t["target"] == target)
            c["objects_other"] += any(t["success"] for t in b if t["target"] == target)
        for x, y in zip(a, b, strict=True):
            c = out[_class_of(scene, x["target"])]
            c["trials"] += 1
            c["full"] += x["success"]
            c["other"] += y["success"]
            c["lost"] += x["success"] and not y["success"]
            c["gained"] += y["success"] and not x["success"]
            c[f"other_{y['reason']}"] += 1
    return out


def main(argv: list[str]) -> int:
    full, other = Path(argv[0]), Path(argv[1])
    table = compare(full, other)
    head = ("class", "trials", "full +1", "other +1", "lost", "gained", "objects", "any +1 full", "any +1 other")
    print(" | ".join(head))
    for cls, c in sorted(table.items()):
        keys = ("trials", "full", "other", "lost", "gained", "objects", "objects_full", "objects_other")
        print(" | ".join([cls, *(str(c[k]) for k in keys)]))
    if len(argv) > 2:
        report = {"full": str(full), "other": str(other), "by_class": {k: dict(v) for k, v in table.items()}}
        Path(argv[2]).write_text(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
