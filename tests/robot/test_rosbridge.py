"""The rosbridge backend over a real websocket against the project's rosbridge v2 test server."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

from robot.backends.base import RobotError, RobotUnavailable, joint_names
from robot.backends.rosbridge import connect_rosbridge
from robot.pick import PickError, execute_pick, plan_pick
from robot.pose import grasp_to_pose
from robot.sources import RosTopicSource
from robot.transforms import quat_from_euler
from robot_emulator.baxter import GRIPPER_ID
from robot_emulator.rosbridge_server import RosbridgeServer

DOWN = quat_from_euler(np.pi, 0, 0.3)


def _eventually(predicate, timeout_s: float = 2.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        assert time.monotonic() < deadline, "condition not reached in time"
        time.sleep(0.02)


@pytest.fixture
def bridge():
    server = RosbridgeServer().start()
    robot = connect_rosbridge("127.0.0.1", server.port, timeout_s=3)
    yield server, robot
    robot.close()
    server.stop()
    assert server.protocol_errors == []


def test_enable_and_state(bridge):
    server, robot = bridge
    assert not server.baxter.enabled
    robot.enable(timeout_s=3)
    assert robot.state().enabled and server.baxter.enabled
    assert any(topic == "enable" and msg == {"data": True} for topic, msg in server.baxter.log)
    for op in ("advertise", "publish", "subscribe"):
        assert server.ops[op] > 0


def test_ik_valid_and_unreachable(bridge):
    server, robot = bridge
    sol = robot.solve_ik(np.array([0.7, 0.2, -0.1]), DOWN)
    assert set(sol) == set(joint_names("left"))
    req = next(msg for topic, msg in server.baxter.log if topic == "left/ik")
    assert req["seed_mode"] == 0 and req["pose_stamp"][0]["header"]["frame_id"] == "base"
    assert robot.solve_ik(np.array([3.0, 0.0, 0.0]), DOWN) is None
    assert server.ops["call_service"] == 2


def test_joint_command_republished_until_within_tolerance(bridge):
    server, robot = bridge
    robot.enable()
    target = np.array([0.7, 0.2, -0.1])
    sol = robot.solve_ik(target, DOWN)
    assert robot.move_to_joints(sol, timeout_s=5)
    commands = [m for t, m in server.baxter.log if t == "left/joint_command"]
    assert len(commands) > 3  # the emulator moves a fraction per command
    assert all(c["mode"] == 1 and c["names"] == list(sol) for c in commands)
    _eventually(lambda: np.allclose(robot.endpoint_pose()[0], target, atol=1e-9))
    pos, quat = robot.endpoint_pose()
    np.testing.assert_allclose(pos, target, atol=1e-9)
    assert abs(abs(np.dot(quat, DOWN)) - 1) < 1e-9


def test_move_times_out_when_disabled(bridge):
    server, robot = bridge
    sol = robot.solve_ik(np.array([0.7, 0.2, -0.1]), DOWN)
    assert robot.move_to_joints(sol, timeout_s=0.3) is False
    assert "joint command while disabled" in server.baxter.errors
    with pytest.raises(RobotError, match="not joints of the left limb"):
        robot.move_to_joints({"right_s0": 0.0})


def test_gripper_calibrate_then_go_with_id_from_state(bridge):
    server, robot = bridge
    with pytest.raises(RobotError, match="calibrate it first"):
        robot.gripper_go(50)
    robot.gripper_calibrate(timeout_s=3)
    robot.gripper_go(30)
    assert robot.state().gripper_position == pytest.approx(30)
    server.baxter.object_percent["left"] = 22.0
    robot.gripper_close()
    st = robot.state()
    assert st.gripping and st.gripper_position == pytest.approx(22.0)
    cmds = [m for t, m in server.baxter.log if t == "left/gripper_command"]
    assert [c["command"] for c in cmds] == ["calibrate", "go", "go"]
    assert all(c["id"] == GRIPPER_ID for c in cmds)
    assert json.loads(cmds[1]["args"]) == {"position": 30.0}
    assert [c["sequence"] for c in cmds] == [1, 2, 3]


def test_camera_topic_source(bridge):
    server, robot = bridge
    src = RosTopicSource(robot.transport.subscribe, "/cameras/left_hand_camera/image", timeout_s=3)
    a, b = src.read(), src.read()
    assert a.image.shape == (48, 64, 3) and a.image.dtype == np.uint8
    np.testing.assert_array_equal(a.image[5, :, 1], np.arange(64))
    assert b.stamp_ns > a.stamp_ns and b.image[0, 0, 0] != a.image[0, 0, 0]


def test_pick_sequence_over_rosbridge(bridge, sim_calib):
    server, robot = bridge
    pose = grasp_to_pose(np.array([320, 240, 40, 20, 0.4]), sim_calib, sim_calib.base_from_camera())
    server.baxter.object_percent["left"] = 15.0
    robot.enable()
    report = execute_pick(robot, plan_pick(robot, pose, sim_calib), move_timeout_s=5)
    assert report.ok and report.holding
    assert [s["step"] for s in report.steps] == ["gripper_calibrate", "hover", "open", "descend", "close", "lift"]
    # the last reached solution is the lift pose (endpoint_state follows at the emulator's tick rate)
    lift = pose.shifted(sim_calib.pick.lift_height).position
    _eventually(lambda: np.allclose(robot.endpoint_pose()[0], lift, atol=1e-9))


def test_speed_ratio_reaches_the_robot_and_slows_its_joints(bridge):
    server, robot = bridge
    robot.enable()
    start = robot.solve_ik(np.array([0.6, 0.3, 0.0]), DOWN)
    target = robot.solve_ik(np.array([0.7, 0.2, -0.1]), DOWN)
    assert robot.move_to_joints(start, timeout_s=10)
    before = len([m for t, m in server.baxter.log if t == "left/joint_command"])
    robot.set_speed_ratio(0.1)
    _eventually(lambda: server.baxter.speed_ratio["left"] == pytest.approx(0.1))
    assert robot.move_to_joints(target, timeout_s=10)
    slow = len([m for t, m in server.baxter.log if t == "left/joint_command"]) - before
    robot.set_speed_ratio(0.3)
    _eventually(lambda: server.baxter.speed_ratio["left"] == pytest.approx(0.3))
    assert robot.move_to_joints(start, timeout_s=10)  # the same way back at the default speed
    fast = len([m for t, m in server.baxter.log if t == "left/joint_command"]) - before - slow
    assert slow > 1.5 * fast  # a third of the speed: more commands to cover the same distance
    with pytest.raises(RobotError, match="outside"):
        robot.set_speed_ratio(0.0)


def test_unreachable_pose_refused_before_motion(bridge, sim_calib):
    server, robot = bridge
    pose = grasp_to_pose(np.array([320, 240, 40, 20, 0.4]), sim_calib, sim_calib.base_from_camera())
    far = pose.shifted(2.0)
    with pytest.raises(PickError, match="no IK solution"):
        plan_pick(robot, far, sim_calib)
    assert not [t for t, _ in server.baxter.log if t.endswith(("joint_command", "gripper_command"))]


def test_no_rosbridge_is_robot_unavailable():
    with pytest.raises(RobotUnavailable, match="no rosbridge"):
        connect_rosbridge("127.0.0.1", 1, timeout_s=0.5)
