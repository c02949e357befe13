"""sim.cell.fingers: the fingers a cell's calibration describes, read from it."""

from __future__ import annotations

import pytest
import yaml

from robot.calibration import CalibrationError, load_calibration
from sim.cell.fingers import CELL, CELL_CONFIG, cell_fingers, fingers_from
from sim.gripper import SIM_FINGERS


def test_the_simulated_cells_fingers_are_its_calibrations_gripper():
    gripper = load_calibration(CELL_CONFIG).gripper
    fingers = fingers_from(CELL)
    assert (fingers.closed_gap, fingers.tip_clearance) == (gripper.min_opening, gripper.table_clearance)
    assert fingers.closed_gap > SIM_FINGERS.closed_gap  # Baxter's narrow fingers never close fully
    fingers.validate()  # and sim's gripper can make them


def test_another_calibration_gives_its_own_fingers(tmp_path):
    data = yaml.safe_load(CELL_CONFIG.read_text())
    data["gripper"] |= {"min_opening": 0.0, "max_opening": 0.0417, "table_clearance": 0.002}
    path = tmp_path / "closes-fully.yaml"
    path.write_text(yaml.safe_dump(data))
    fingers = fingers_from(path)
    assert (fingers.closed_gap, fingers.tip_clearance) == (0.0, 0.002)
    assert fingers == cell_fingers(load_calibration(path))


def test_a_file_that_is_no_calibration_is_named(tmp_path):
    path = tmp_path / "fingers.yaml"
    path.write_text("gripper: [0.016]\n")
    with pytest.raises(CalibrationError, match="fingers.yaml"):
        fingers_from(path)
