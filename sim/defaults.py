"""Default knobs shared by the CLI and the modules (imports nothing heavy, so building the CLI never loads pybullet)."""

DEFAULT_ANTIPODAL = 8  # antipodal candidates per object
DEFAULT_RANDOM = 4  # random candidates per object
TRAIN_OBJECTS = "0-899"  # the only objects data generation accepts
EVAL_OBJECTS = "900-999"  # held-out random_urdfs: the default of evaluate
RESULTS = "results.json"  # what sim evaluate writes into its --out folder (read by sim.choice's scripts)
CAMERA_HEIGHT_RANGE = (0.60, 0.70)  # m above the table, randomised scenes (sim.randomise)
ENGINES = ("local", "ray")  # how sim generate runs its per-scene work (sim.engines)
HELDOUT_TOOL_SCENE_START = 100_000  # first held-out tool scene index (robot --sim --object, bench_objects)
ABSENT_TOOL_FRACTION = 0.2  # tool trials that ask for a tool the scene does not have
# Validation tool scenes (choosing the detector's threshold): heldout indices 50000-99999, before the held-out
# scenes the figures use and beyond the detector's mAP set (heldout 0-199); never in the training split.
VALIDATION_TOOL_SCENE_START = 50_000
