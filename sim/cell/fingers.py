"""A cell's fingers as ``sim``'s gripper model takes them, read from the cell's calibration, their one home.

The simulated cell's calibration (:data:`CELL_CONFIG`) describes its Baxter's fingers: ``gripper.min_opening``,
the gap they close to, and ``gripper.table_clearance``, how close to the table the fingertips come.
:func:`cell_fingers` turns any calibration into the :class:`sim.gripper.Fingers` that label grasps that
gripper can make (``sim generate --fingers cell`` or ``--fingers CONFIG.yaml``); nothing else writes those
numbers down.
"""

from __future__ import annotations

from pathlib import Path

from robot.calibration import CONFIGS, Calibration, load_calibration
from sim.gripper import Fingers

__all__ = ["CELL", "CELL_CONFIG", "cell_fingers", "fingers_from"]

CELL = "cell"  # the name of the simulated cell's fingers on the command line
CELL_CONFIG = CONFIGS / "sim_fixed_camera.yaml"  # the simulated cell's calibration (robot pick --sim)


def cell_fingers(calib: Calibration) -> Fingers:
    """The fingers of a cell's calibration: its gripper's closed gap and table clearance."""
    return Fingers(closed_gap=calib.gripper.min_opening, tip_clearance=calib.gripper.table_clearance)


def fingers_from(source: str | Path) -> Fingers:
    """:data:`CELL` (the simulated cell's) or a calibration YAML -> its fingers; raises
    :class:`robot.calibration.CalibrationError` (a ``ValueError``) for a file that is no calibration."""
    return cell_fingers(load_calibration(CELL_CONFIG if str(source) == CELL else source))
