"""Fixtures of the robot-client tests."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from robot_testlib import CONFIGS, FakeDetector, serve

from robot.calibration import Calibration, load_calibration


@pytest.fixture
def sim_calib() -> Calibration:
    return load_calibration(CONFIGS / "sim_fixed_camera.yaml")


@pytest.fixture
def fake_service():
    """(servicer, 'host:port') of a running fake GraspDetector."""
    servicer = FakeDetector()
    server, port = serve(servicer)
    yield servicer, f"127.0.0.1:{port}"
    server.stop(grace=None)


@pytest.fixture
def frames(tmp_path) -> str:
    """An image directory of one grey 640x480 frame."""
    d = tmp_path / "frames"
    d.mkdir()
    cv2.imwrite(str(d / "f0.png"), np.full((480, 640, 3), 120, np.uint8))
    return str(d)
