"""Calibration YAML loading and validation."""

from __future__ import annotations

import numpy as np
import pytest
import yaml
from robot_testlib import CONFIGS

from robot.calibration import CalibrationError, load_calibration
from robot.transforms import quat_from_euler, quat_from_matrix


def test_shipped_configs_load():
    for path in CONFIGS.glob("*.yaml"):
        calib = load_calibration(path)
        assert calib.gripper.max_opening > calib.gripper.min_opening
        t = calib.extrinsic.transform.matrix()
        np.testing.assert_allclose(t[:3, :3] @ t[:3, :3].T, np.eye(3), atol=1e-5)


def test_hand_eye_needs_endpoint_and_composes():
    calib = load_calibration(CONFIGS / "baxter_left_hand_camera.yaml")
    assert calib.hand_eye
    with pytest.raises(CalibrationError, match="endpoint pose"):
        calib.base_from_camera()
    ep = (np.array([0.6, 0.2, 0.1]), quat_from_euler(np.pi, 0, 0.4))
    t = calib.base_from_camera(ep)
    # the camera's offset in the endpoint frame, rotated into base by the endpoint orientation
    from robot.transforms import matrix_from_quat

    expected = ep[0] + matrix_from_quat(ep[1]) @ np.array(calib.extrinsic.transform.translation)
    np.testing.assert_allclose(t[:3, 3], expected, atol=1e-9)


def _write(tmp_path, data) -> str:
    p = tmp_path / "c.yaml"
    p.write_text(yaml.safe_dump(data))
    return str(p)


def test_invalid_files_say_why(tmp_path, sim_calib):
    with pytest.raises(CalibrationError, match="cannot read"):
        load_calibration(tmp_path / "missing.yaml")
    (tmp_path / "bad.yaml").write_text("camera: [unclosed")
    with pytest.raises(CalibrationError, match="not valid YAML"):
        load_calibration(tmp_path / "bad.yaml")
    data = sim_calib.model_dump(mode="json")
    data["extrinsic"]["transform"]["rpy"] = [0, 0, 0]  # both rotations
    with pytest.raises(CalibrationError, match="exactly one"):
        load_calibration(_write(tmp_path, data))
    data = sim_calib.model_dump(mode="json")
    data["workspace"]["min"][2] = 1.0
    with pytest.raises(CalibrationError, match="workspace min"):
        load_calibration(_write(tmp_path, data))
    data = sim_calib.model_dump(mode="json")
    data["camera"]["fx"] = -1
    with pytest.raises(CalibrationError, match="fx"):
        load_calibration(_write(tmp_path, data))


def test_gripper_percent_maps_range(sim_calib):
    g = sim_calib.gripper
    assert g.percent(g.min_opening) == 0.0
    assert g.percent(g.max_opening) == 100.0
    assert g.percent((g.min_opening + g.max_opening) / 2) == pytest.approx(50.0)
    assert g.percent(1.0) == 100.0


def test_quaternion_roundtrip():
    rng = np.random.default_rng(0)
    for _ in range(50):
        q = quat_from_euler(*rng.uniform(-np.pi, np.pi, 3))
        from robot.transforms import matrix_from_quat

        q2 = quat_from_matrix(matrix_from_quat(q))
        assert min(np.linalg.norm(q - q2), np.linalg.norm(q + q2)) < 1e-9


def test_table_pixel_size_matches_back_projection(sim_calib):
    from robot.pose import backproject_plane

    mpp = sim_calib.table_metres_per_pixel()
    c = sim_calib.camera
    t = sim_calib.base_from_camera()
    a, b = backproject_plane(c, t, np.array([[c.cx, c.cy], [c.cx + 1.0, c.cy]]), sim_calib.table_height)
    assert mpp == pytest.approx(np.linalg.norm(b - a), rel=0.01)
    assert 0.30 / c.fx < mpp < 0.32 / c.fx  # 0.30 m above the table, tilted ~9.5 degrees


def test_table_pixel_size_needs_a_camera_looking_down(sim_calib):
    up = sim_calib.model_copy(update={"table_height": 0.5})  # the table above the camera
    with pytest.raises(CalibrationError, match="does not look down"):
        up.table_metres_per_pixel()
    hand = load_calibration(CONFIGS / "baxter_left_hand_camera.yaml")
    with pytest.raises(CalibrationError, match="endpoint pose"):
        hand.table_metres_per_pixel()
