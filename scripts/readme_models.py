"""The README's table of shipped models, made from the model store's manifest (``grasp.manifest.load``).

``python scripts/readme_models.py`` prints the table; ``--write README.md`` replaces the table between the README's
two markers; ``--check README.md`` writes nothing and exits 1 when the README's table is not the manifest's.
``--models DIR`` reads another store (default: the shipped one).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from grasp import manifest

BEGIN = "<!-- the models table: python scripts/readme_models.py --write README.md -->"
END = "<!-- end of the models table -->"
# How the README words a manifest figure; a key not listed here is shown with its underscores as spaces.
LABELS = {
    "cornell_validation_top1": "Cornell validation top-1",
    "cornell_validation_top5": "top-5",
    "cornell_unseen_objects_top1": "unseen objects top-1",
    "sim_heldout_single": "simulation held out, single objects lifted",
    "sim_heldout_clutter_attempts": "clutter attempts",
    "ece_heldout_pooled": "score calibration error (pooled)",
    "gflops_per_image": "GFLOPs per image",
    "heldout_cell_map50": "held-out cell frames mAP@0.5",
    "heldout_cell_absent_found": "absent tools found",
    "fresh_validation_mean_recall": "fresh validation scenes mean recall",
    "fresh_validation_absent_found": "absent tools found",
}
NOT_SHOWN = {"doc", "measured_in"}  # where the figures come from: the link, not a figure
HEADER = ("| name | alias (API `model=`) | role | version | headline figures | recipe |\n"
          "| --- | --- | --- | --- | --- | --- |")


def row(entry: manifest.Entry, default: str) -> str:
    """One model's row: its alias (marked when it is the store's default) and its figures in order."""
    alias = f"`{entry.alias}`" + (" (the default)" if entry.alias == default else "")
    figures = "; ".join(f"{LABELS.get(k, k.replace('_', ' '))} {v}" for k, v in entry.figures.items()
                        if k not in NOT_SHOWN)
    if entry.figures.get("doc"):
        figures += f" ([how measured]({entry.figures['doc']}))"
    return f"| `{entry.name}` | {alias} | {entry.role} | {entry.version} | {figures} | `{entry.recipe}` |"


def table(store: manifest.Manifest) -> str:
    """The markdown table of every shipped model, in the manifest's order."""
    return "\n".join([HEADER] + [row(e, store.default) for e in store.entries])


def replaced(readme: str, new_table: str) -> str:
    """The README with the text between its markers replaced by ``new_table``."""
    head, begin, rest = readme.partition(BEGIN)
    _, end, tail = rest.partition(END)
    if not begin or not end:
        raise SystemExit(f"the README has no {BEGIN!r} ... {END!r} markers")
    return f"{head}{BEGIN}\n{new_table}\n{END}{tail}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--write", type=Path, metavar="README", help="replace the README's table")
    group.add_argument("--check", type=Path, metavar="README", help="exit 1 when the README's table is stale")
    parser.add_argument("--models", type=Path, default=manifest.SHIPPED_MODELS_DIR, help="the model store")
    args = parser.parse_args(argv)
    new_table = table(manifest.load(args.models))
    if not (args.write or args.check):
        print(new_table)
        return 0
    readme = (args.write or args.check).read_text(encoding="utf-8")
    wanted = replaced(readme, new_table)
    if args.check:
        stale = wanted != readme
        print(f"{args.check}: the models table is {'stale' if stale else 'up to date'}")
        return 1 if stale else 0
    args.write.write_text(wanted, encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
