"""What a perfectly calibrated score would show: the ECE's sampling floor for the trials behind a calibration figure.

Reads a ``scripts/calibration_heldout.sh`` summary (``results/calibration/calibration-heldout.json``): its pooled
reliability bins stand for the scores (each bin's trials at its mean score: the ECE sees only bin means),
outcomes are drawn as Bernoulli(score), and the ECE of a seed's worth of trials (and of all of them) is
computed 2,000 times (:func:`grasp.evaluation.calibration.ece_sampling_floor`).  Writes the JSON beside it.

``python scripts/ece_floor.py [results/calibration/calibration-heldout.json] [OUT.json]``
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from grasp.evaluation.calibration import ece_sampling_floor

TARGET = 0.05  # issue 13's ECE target
PERCENTILES = (5, 50, 95)


def main(argv: list[str] | None = None) -> None:
    args = argv or sys.argv[1:]
    src = Path(args[0] if args else "results/calibration/calibration-heldout.json")
    out = Path(args[1] if len(args) > 1 else src.with_name("calibration-floor.json"))
    fig = json.loads(src.read_text())
    probs = np.concatenate([np.full(r["count"], r["mean_score"]) for r in fig["reliability"] if r["count"]])
    per_seed = round(fig["trials"] / len(fig["seeds"]))
    rows = {}
    for name, n in (("per_seed", per_seed), ("pooled", fig["trials"])):
        floor = ece_sampling_floor(probs, n)
        rows[name] = {
            "trials": n,
            "floor_mean": round(float(floor.mean()), 4),
            "floor_percentiles": dict(
                zip(map(str, PERCENTILES), np.percentile(floor, PERCENTILES).round(4).tolist(), strict=True)
            ),
            f"share_at_or_below_{TARGET}": round(float((floor <= TARGET).mean()), 3),
        }
    result = {"source": str(src), "measured_per_seed": fig["ece_per_seed"], "measured_pooled": fig["ece_pooled"],
              **rows}
    out.write_text(json.dumps(result, indent=1) + "\n")
    print(json.dumps(result))


if __name__ == "__main__":
    main()
