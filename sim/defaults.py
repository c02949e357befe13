"""Default knobs shared by the CLI and the modules (imports nothing heavy, so building the CLI never loads pybullet).

Shell scripts read them too: ``python -m sim.defaults NAME`` prints one (a sequence space-separated).
"""

import sys

DEFAULT_ANTIPODAL = 8  # antipodal candidates per object
DEFAULT_RANDOM = 4  # random candidates per object
TRAIN_OBJECTS = "0-899"  # the only objects data generation accepts
EVAL_OBJECTS = "900-999"  # held-out random_urdfs: the default of evaluate
HELDOUT_SEEDS = (1, 2, 3, 4)  # the held-out figures' seeds (seed 0 was used while developing; 100+: validation)
RESULTS = "results.json"  # what sim evaluate writes into its --out folder (read by sim.choice's scripts)
CAMERA_HEIGHT_RANGE = (0.60, 0.70)  # m above the table, randomised scenes (sim.randomise)
ENGINES = ("local", "ray")  # how sim generate runs its per-scene work (sim.engines)
HELDOUT_TOOL_SCENE_START = 100_000  # first held-out tool scene index (robot --sim --object, bench_objects)
ABSENT_TOOL_FRACTION = 0.2  # tool trials that ask for a tool the scene does not have
# Validation tool scenes (choosing the detector's threshold): heldout indices 50000-99999, before the held-out
# scenes the figures use and beyond the detector's mAP set (heldout 0-199); never in the training split.
VALIDATION_TOOL_SCENE_START = 50_000
OPENING_SCALES = (1.0, 1.15, 1.3, 1.45, 1.6)  # the opening sweep's candidate scales (sim.choice.choose_opening)


def main(argv: list[str] | None = None) -> int:
    """Print the constant named by the one argument; 2 if there is no such constant."""
    names = sys.argv[1:] if argv is None else argv
    value = globals().get(names[0]) if len(names) == 1 and names[0].isupper() else None
    if value is None:
        print(f"usage: python -m sim.defaults NAME (one of {', '.join(n for n in globals() if n.isupper())})",
              file=sys.stderr)
        return 2
    print(*(value if isinstance(value, tuple) else (value,)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
