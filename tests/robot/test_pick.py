"""The pick sequence on the dry-run backend: order, logging, refusal before motion."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from robot.backends.base import DEFAULT_SPEED_RATIO
from robot.backends.dryrun import DryRunBackend
from robot.calibration import Calibration
from robot.pick import PickError, execute_pick, plan_pick
from robot.pose import grasp_to_pose
from robot.transforms import matrix_from_quat


def _pose(calib):
    return grasp_to_pose(np.array([300.0, 250.0, 50.0, 20.0, 0.6]), calib, calib.base_from_camera())


def test_dry_run_logs_every_command_in_order(sim_calib, caplog):
    data = sim_calib.model_dump()
    data["pick"]["handover"] = {"translation": (0.7, 0.5, 0.1), "quaternion": (0.0, 1.0, 0.0, 0.0)}
    data["pick"]["carry_speed_ratio"] = None  # the arm's own speed throughout (the next test sets one)
    calib = Calibration.model_validate(data)
    robot = DryRunBackend()
    pose = _pose(calib)
    with caplog.at_level(logging.INFO, logger="robot.backends.dryrun"):
        plan = plan_pick(robot, pose, calib)
        robot.enable()
        report = execute_pick(robot, plan)
    kinds = [(c["op"], c.get("cmd")) for c in robot.commands]
    assert kinds == [("solve_ik", None)] * 4 + [
        ("enable", None),
        ("gripper", "calibrate"),
        ("joint_command", None),
        ("gripper", "go"),
        ("joint_command", None),
        ("gripper", "go"),
        ("joint_command", None),
        ("joint_command", None),
        ("gripper", "go"),
    ]
    assert report.ok
    ik = [c for c in robot.commands if c["op"] == "solve_ik"]
    z = [c["position"][2] for c in ik[:3]]
    assert z[0] == pytest.approx(z[1] + calib.pick.hover_height, abs=1e-4)  # hover above grasp
    assert z[2] == pytest.approx(z[1] + calib.pick.lift_height, abs=1e-4)
    assert all(c["frame_id"] == "base" for c in ik)
    gos = [c["args"]["position"] for c in robot.commands if c.get("cmd") == "go"]
    assert gos[0] == pytest.approx(plan.open_percent, abs=0.01) and gos[1] == 0.0 and gos[2] == 100.0
    assert plan.open_percent == pytest.approx(calib.gripper.percent(pose.opening + calib.gripper.margin))
    assert caplog.text.count("dry-run") == len(robot.commands)
    # the commanded orientation points the gripper down
    r = matrix_from_quat(np.array(ik[1]["orientation"]))
    np.testing.assert_allclose(r[:, 2], [0, 0, -1], atol=1e-4)


class _NoIK(DryRunBackend):
    def __init__(self, fail_at: int) -> None:
        super().__init__()
        self.calls, self.fail_at = 0, fail_at

    def solve_ik(self, position, orientation):
        self.calls += 1
        return None if self.calls == self.fail_at else super().solve_ik(position, orientation)


@pytest.mark.parametrize("fail_at", [1, 2, 3])
def test_missing_ik_refuses_before_any_motion(sim_calib, fail_at):
    robot = _NoIK(fail_at)
    with pytest.raises(PickError, match="no IK solution"):
        plan_pick(robot, _pose(sim_calib), sim_calib)
    assert all(c["op"] == "solve_ik" for c in robot.commands)


class _Stuck(DryRunBackend):
    def move_to_joints(self, joints, timeout_s=15.0, tolerance=0.0087):
        super().move_to_joints(joints, timeout_s, tolerance)
        return len([c for c in self.commands if c["op"] == "joint_command"]) < 2


def test_failed_motion_stops_the_sequence(sim_calib):
    robot = _Stuck()
    plan = plan_pick(robot, _pose(sim_calib), sim_calib)
    with pytest.raises(PickError, match="descend"):
        execute_pick(robot, plan)
    assert [c.get("cmd") for c in robot.commands if c["op"] == "gripper"] == ["calibrate", "go"]


def _carrying(calib: Calibration, ratio: float | None) -> Calibration:
    return calib.model_copy(update={"pick": calib.pick.model_copy(update={"carry_speed_ratio": ratio})})


def test_the_lift_and_carry_run_at_the_carry_speed_and_the_default_comes_back(sim_calib):
    robot = DryRunBackend()
    execute_pick(robot, plan_pick(robot, _pose(sim_calib), _carrying(sim_calib, 0.1)))
    ops = [(c["op"], c.get("cmd"), c.get("data")) for c in robot.commands if c["op"] != "solve_ik"]
    close = ops.index(("gripper", "go", None), ops.index(("gripper", "go", None)) + 1)
    assert ops[close + 1] == ("speed_ratio", None, 0.1) and ops[close + 2][0] == "joint_command"  # then the lift
    assert ops[-1] == ("speed_ratio", None, DEFAULT_SPEED_RATIO)
    assert not any(op == "speed_ratio" for op, _, _ in ops[:close])  # hover and descent at the arm's own speed
    plain = DryRunBackend()
    execute_pick(plain, plan_pick(plain, _pose(sim_calib), _carrying(sim_calib, None)))
    assert not any(c["op"] == "speed_ratio" for c in plain.commands)  # unset: never sent


def test_the_carry_moves_get_the_time_their_speed_needs(sim_calib):
    class _Timed(DryRunBackend):
        timeouts: list[float] = []

        def move_to_joints(self, joints, timeout_s=15.0, tolerance=0.0087):
            self.timeouts.append(timeout_s)
            return super().move_to_joints(joints, timeout_s, tolerance)

    data = sim_calib.model_dump()
    data["pick"]["handover"] = {"translation": (0.7, 0.5, 0.1), "quaternion": (0.0, 1.0, 0.0, 0.0)}
    calib = _carrying(Calibration.model_validate(data), 0.1)
    robot = _Timed()
    execute_pick(robot, plan_pick(robot, _pose(calib), calib), move_timeout_s=10.0)
    assert robot.timeouts == pytest.approx([10.0, 10.0, 30.0, 30.0])  # hover, descend; lift, hand-over at a third


def test_a_failed_lift_still_restores_the_speed(sim_calib):
    class _StuckLift(DryRunBackend):
        def move_to_joints(self, joints, timeout_s=15.0, tolerance=0.0087):
            super().move_to_joints(joints, timeout_s, tolerance)
            return len([c for c in self.commands if c["op"] == "joint_command"]) < 3

    robot = _StuckLift()
    with pytest.raises(PickError, match="lift"):
        execute_pick(robot, plan_pick(robot, _pose(sim_calib), _carrying(sim_calib, 0.1)))
    assert [c["data"] for c in robot.commands if c["op"] == "speed_ratio"] == [0.1, DEFAULT_SPEED_RATIO]
