"""The table of ``scripts/tools_cell.sh``: per tool, delivered rate (present-tool trials) as mean +- stdev over the
seeds, failure breakdown and arm motions on absent-tool trials; writes ``DIR/summary.json`` and prints markdown.

``python scripts/tools_cell_table.py results/objects/cell``
"""

from __future__ import annotations

import json
import statistics
import sys
from collections import Counter
from pathlib import Path

TOOLS = ("hammer", "screwdriver", "wrench", "pliers", "spanner", "file")


def summarise(folder: Path) -> dict:
    """Per tool: the seeds' delivered rates, their mean and stdev, outcome counts and absent-tool motions."""
    out: dict = {}
    for tool in TOOLS:
        runs = sorted(folder.glob(f"{tool}-seed*.json"))
        if not runs:
            continue
        reports = [json.loads(p.read_text()) for p in runs]
        rates = [r["delivered_rate"] for r in reports if r["delivered_rate"] is not None]
        present: Counter = Counter()
        for r in reports:
            for rec in r["records"]:
                if rec["present"]:
                    present[rec["outcome"] if rec["outcome"] != "nothing" else f"nothing:{rec.get('stage', '')}"] += 1
        out[tool] = {
            "reports": [p.name for p in runs],
            "seeds": [r["seed"] for r in reports],
            "delivered_rates": rates,
            "delivered_mean": round(statistics.mean(rates), 4) if rates else None,
            "delivered_stdev": round(statistics.stdev(rates), 4) if len(rates) > 1 else None,
            "present_trials": sum(r["present_trials"] for r in reports),
            "present_outcomes": dict(present),
            "absent_trials": sum(r["absent_trials"] for r in reports),
            "absent_moved": sum(r["absent_moved"] for r in reports),
            # picks made while the gripper held nothing after the lift (robot pick --attempts); older reports: 1
            "attempts": max(r.get("attempts", 1) for r in reports),
            "first_attempt_delivered": sum(r.get("first_attempt_delivered", 0) for r in reports)
            if all("first_attempt_delivered" in r for r in reports)
            else None,
            "model_versions": sorted({f"multi@{r['model_version']}" for r in reports}),
        }
    return out


def markdown(summary: dict) -> str:
    rows = ["| tool | delivered, mean ± stdev over seeds | present trials: delivered / not found / wrong object / "
            "nothing held (missed, dropped, other stages) | absent trials: arm moved |", "| --- | --- | --- | --- |"]
    for tool, s in summary.items():
        o = s["present_outcomes"]
        nothing = {k.split(":", 1)[1]: v for k, v in o.items() if k.startswith("nothing:")}
        other = sum(v for k, v in nothing.items() if k not in ("missed", "dropped"))
        spread = f" ± {100 * s['delivered_stdev']:.0f}" if s["delivered_stdev"] is not None else ""
        rows.append(
            f"| {tool} | {100 * s['delivered_mean']:.0f}{spread} % | "
            f"{o.get('delivered', 0)} / {o.get('not_found', 0)} / {o.get('wrong_object', 0)} / "
            f"{nothing.get('missed', 0)}, {nothing.get('dropped', 0)}, {other} of {s['present_trials']} | "
            f"{s['absent_moved']} of {s['absent_trials']} |"
        )
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> None:
    folder = Path((argv or sys.argv[1:] or ["results/objects/cell"])[0])
    summary = summarise(folder)
    (folder / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    print(markdown(summary))


if __name__ == "__main__":
    main()
