"""The rospy backend against a real roscore and a rospy node serving the Baxter interfaces.

Needs Debian's ROS 1 packages (.ci/apt-packages.txt) visible to this interpreter
(``python -m robot.ros_env``); skipped with the reason otherwise.  The client runs in a
subprocess (``rospy_client_check.py``) so rospy's threads stay out of the pytest process.
"""

from __future__ import annotations

import importlib.util
import json
import os
import shutil
import socket
import subprocess
import sys
import time
import xmlrpc.client
from pathlib import Path

import numpy as np
import pytest

ROS_MISSING = None
if shutil.which("roscore") is None:
    ROS_MISSING = "roscore not installed (apt: python3-rosmaster python3-roslaunch rosout ...)"
elif importlib.util.find_spec("rospy") is None or importlib.util.find_spec("genpy") is None:
    ROS_MISSING = "rospy/genpy not importable here: run `python -m robot.ros_env` in this venv"
pytestmark = pytest.mark.skipif(ROS_MISSING is not None, reason=ROS_MISSING or "")

MASTER_WAIT_S = 20.0
CLIENT_TIMEOUT_S = 60.0
CHECK_SCRIPT = Path(__file__).with_name("rospy_client_check.py")
REPO = Path(__file__).resolve().parents[2]  # robot_emulator is run from the checkout (it is not installed)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _master_online(uri: str) -> bool:
    try:
        with xmlrpc.client.ServerProxy(uri) as master:
            code, _, _ = master.getPid("/test")
            return code == 1
    except OSError:
        return False


@pytest.fixture(scope="module")
def report(tmp_path_factory) -> dict:
    port = _free_port()
    uri = f"http://127.0.0.1:{port}"
    env = dict(
        os.environ,
        ROS_MASTER_URI=uri,
        ROS_HOSTNAME="127.0.0.1",
        ROS_HOME=str(tmp_path_factory.mktemp("roshome")),
        ROS_LOG_DIR=str(tmp_path_factory.mktemp("roslog")),
    )
    core = subprocess.Popen(["roscore", "-p", str(port)], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    node = None
    try:
        deadline = time.monotonic() + MASTER_WAIT_S
        while not _master_online(uri):
            assert time.monotonic() < deadline, "roscore did not come up"
            time.sleep(0.1)
        node = subprocess.Popen(
            [sys.executable, "-m", "robot_emulator.ros_node"], env=env, cwd=REPO, stdout=subprocess.PIPE,
            text=True,
        )
        line = node.stdout.readline()
        assert "ready" in line, f"test node did not start: {line!r}"
        out = subprocess.run(
            [sys.executable, str(CHECK_SCRIPT)], env=env, capture_output=True, text=True, timeout=CLIENT_TIMEOUT_S
        )
        assert out.returncode == 0, out.stderr[-3000:]
        return json.loads(out.stdout.strip().splitlines()[-1])
    finally:
        for proc in (node, core):
            if proc is not None:
                proc.terminate()
                proc.wait(10)


def test_generated_classes_match_real_baxter_md5(report):
    assert report["md5"]["SolvePositionIK"] == "18cc92fd96853eb10b34de0b5c7d3cba"
    assert report["md5"]["JointCommand"].startswith("19bfec84")
    assert report["md5"]["EndEffectorCommand"].startswith("c003234e")
    assert report["roundtrip_ok"]


def test_enable_ik_move_over_ros(report):
    assert report["enabled"]
    assert report["ik_joints"] == sorted(f"left_{j}" for j in ("s0", "s1", "e0", "e1", "w0", "w1", "w2"))
    assert report["unreachable_is_none"]
    assert report["moved"]
    np.testing.assert_allclose(report["endpoint"], [0.72, 0.25, -0.12], atol=1e-9)


def test_gripper_over_ros(report):
    assert report["gripper_after_go"] == pytest.approx(60.0)
    assert report["gripper_after_open"] == pytest.approx(100.0)


def test_camera_topic_over_ros(report):
    assert report["image_shape"] == [48, 64, 3]
    assert report["image_row"] == list(range(64))
