"""Issue 29's one-pass alternatives side by side on Cornell validation (the seed-0 object split; validation only).

Rows: v4 (`multi`), v8 at one view (the students' starting point) and averaged over the eight symmetries
(`multi-avg`), the students distilled from it -- ``--first`` (the score map and offsets as soft targets) and
``--student`` (``recipes/multigrasp-distilled.yaml``'s train stage: the listwise term too) -- each at one view and
averaged again; with ``--control``, the same schedule from the same weights with the labels alone (the eight
symmetries as augmentation, no teacher), trained when its folder has no ``best.pt``.  Every model is opened to
v8's 1.3 (as shipped), exported through ``grasp export`` (parity checked) and scored by ``grasp evaluate``.

    python scripts/distill_ablation.py [--first runs/distill-ablation/kd-bce/best.pt]
        [--student runs/multigrasp-distilled/train/best.pt] [--control runs/distill-ablation/labels-only]
        [--out results/distillation/cornell-validation.json]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
RECIPE = REPO / "recipes" / "multigrasp-distilled.yaml"
CORNELL = "../shared/data/cornell-crops"
OPENING = "1.3"  # v8's opening scale, as every row ships
INIT = REPO / "runs" / "multigrasp-distilled" / "train" / "init.pt"  # the recipe's train stage writes it


def grasp(*argv: object) -> str:
    cmd = [sys.executable, "-m", "grasp_cli.main", *map(str, argv)]
    print("$", " ".join(cmd[2:]), file=sys.stderr, flush=True)
    return subprocess.run(cmd, cwd=REPO, check=True, capture_output=True, text=True).stdout


def control_argv(run: Path) -> list[str]:
    """The recipe's own train-stage command (``recipe_stages.train_argv``) without its teacher, into
    ``run``/train, from the init checkpoint the recipe's run made (its parent with the calibration dropped)."""
    from grasp_cli.recipe_spec import load_recipe
    from grasp_cli.recipe_stages import Context, train_argv

    recipe = load_recipe(RECIPE)
    stage = next(s for s in recipe.stages if s.kind == "train")
    settings = {k: v for k, v in stage.effective(False).items() if k != "teacher"}
    return train_argv(Context(recipe, run, smoke=False), settings, str(INIT))


def score(checkpoint: Path | str, work: Path, name: str, symmetries: str = "") -> dict:
    """Cornell validation top-1 / top-5 of ``checkpoint`` opened to OPENING, exported (``symmetries``)."""
    opened, onnx = work / f"{name}.pt", work / f"{name}.onnx"
    if not onnx.exists():
        grasp("calibrate", "--checkpoint", checkpoint, "--opening-scale", OPENING, "--out", opened)
        grasp("export", opened, "--out", onnx, "--version", name, "--data", CORNELL,
              *(["--symmetries", symmetries] if symmetries else []))
    return json.loads(grasp("evaluate", "--model", onnx, "--data", CORNELL, "--split", "object").splitlines()[-1])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--first", type=Path, default=Path("runs/distill-ablation/kd-bce/best.pt"),
                    help="the first student (score map and offsets as soft targets, no listwise term)")
    ap.add_argument("--student", type=Path, default=Path("runs/multigrasp-distilled/train/best.pt"))
    ap.add_argument("--control", type=Path, default=None,
                    help="a labels-only run folder: its train/ is trained when it has no best.pt")
    ap.add_argument("--work", type=Path, default=Path("runs/distill-ablation/onnx"))
    ap.add_argument("--out", type=Path, default=Path("results/distillation/cornell-validation.json"))
    args = ap.parse_args(argv)
    work = args.work
    work.mkdir(parents=True, exist_ok=True)
    rows = {
        "v4 (multi, one view)": score("models/checkpoints/multigrasp-v4.pt", work, "v4"),
        "v8, one view": score("models/checkpoints/multigrasp-v8.pt", work, "v8-one"),
        "v8, eight views (multi-avg)": score("models/checkpoints/multigrasp-v8.pt", work, "v8-avg", "all"),
        "student: score map + offsets, one view": score(args.first, work, "first"),
        "student: score map + offsets, eight views": score(args.first, work, "first-avg", "all"),
        "student: + listwise term, one view": score(args.student, work, "student"),
        "student: + listwise term, eight views": score(args.student, work, "student-avg", "all"),
    }
    if args.control is not None:
        if not (args.control / "train" / "best.pt").exists():
            grasp(*control_argv(args.control))
        rows["labels only, eight symmetries as augmentation, one view"] = score(args.control / "train" / "best.pt",
                                                                                work, "control")
    report = {"what": "Cornell validation (seed-0 object split) of issue 29's one-pass alternatives, opened to "
                      f"{OPENING}", "command": "python scripts/distill_ablation.py", "first": str(args.first),
              "student": str(args.student), "control": str(args.control), "rows": rows}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=1) + "\n")
    print("| model | top-1 | top-5 |\n| --- | --- | --- |")
    for name, r in rows.items():
        print(f"| {name} | {100 * r['top1']:.1f} % | {100 * r['top5']:.1f} % |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
