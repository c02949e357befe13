"""Training curves of a detector run: ``python scripts/objdet_curves.py RUN/log.jsonl OUT.png``.

Left: the three loss terms per epoch; right: held-out mAP@0.5 per dataset root (``val_map50_by_data``) and their
mean, the figure that picks ``best.pt``.  Logs of runs before the shared loop (``train.jsonl``, the same keys
without ``val_``, e.g. ``results/training/objdet-v4.jsonl``) read alike.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def _row(rec: dict) -> dict:
    """A log row with its validation keys as the shared loop writes them (``val_map50``)."""
    return {("val_" + k if k.startswith("map50") else k): v for k, v in rec.items()}


def main(log: str, out: str) -> None:
    recs = [_row(json.loads(line)) for line in Path(log).read_text().splitlines() if line.strip()]
    epochs = [r["epoch"] for r in recs]
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.8))
    for key in ("loss_obj", "loss_box", "loss_cls"):
        a.plot(epochs, [r[key] for r in recs], label=key.removeprefix("loss_"))
    a.set(xlabel="epoch", ylabel="training loss", title="losses")
    a.legend()
    for root in recs[0].get("val_map50_by_data", {}):
        b.plot(epochs, [r["val_map50_by_data"][root] for r in recs], label=Path(root).name)
    b.plot(epochs, [r["val_map50"] for r in recs], "k--", label="mean (selects best.pt)")
    best = max(recs, key=lambda r: r["val_map50"])
    b.scatter([best["epoch"]], [best["val_map50"]], color="k", zorder=3)
    b.set(xlabel="epoch", ylabel="held-out mAP@0.5", title=f"best: epoch {best['epoch']}, {best['val_map50']:.3f}")
    b.set_ylim(0, 1)
    b.legend()
    fig.tight_layout()
    fig.savefig(out, dpi=110)


if __name__ == "__main__":
    main(*sys.argv[1:3])
