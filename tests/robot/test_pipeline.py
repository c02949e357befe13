"""robot.pipeline on the dry-run backend: the rule's choice, or its runner-up the gripper can make; the retries."""

from __future__ import annotations

import time

import numpy as np
import pytest
from robot_testlib import bar_depth, grasp_pixels

from robot.backends.dryrun import DryRunBackend
from robot.detections import GraspCandidates
from robot.pipeline import (
    EXECUTED,
    FITTED,
    NO_GRASP,
    NO_IK,
    PLANNED,
    REFUSED,
    TURNED,
    attempt_pick,
    pick_until_held,
)
from robot.selection import SelectionRule
from robot.sources import CapturedFrame

NARROW, WIDE = 8.0, 50.0  # px: ~4 mm (under the 16 mm closed gap) and ~26 mm at 0.52 mm per pixel


def _det(widths: list[float], scores: list[float], age_s: float = 0.0) -> GraspCandidates:
    rects = np.array([[300.0 + 20 * i, 250.0, w, 20.0, 0.3] for i, w in enumerate(widths)])
    return GraspCandidates(frame_id=1, capture_time_ns=time.time_ns() - int(age_s * 1e9), rects=rects,
                           scores=np.array(scores), width=640, height=480)


def _frame() -> CapturedFrame:
    return CapturedFrame(image=np.zeros((480, 640, 3), np.uint8), stamp_ns=time.time_ns(), frame_id=1)


def test_a_too_narrow_best_grasp_falls_back_to_the_next(sim_calib):
    robot = DryRunBackend()
    a = attempt_pick(robot, _det([NARROW, WIDE], [0.9, 0.6]), _frame(), sim_calib, SelectionRule(), False,
                     plan_only=True)
    assert a.stage == PLANNED and a.selected.index == 1
    assert sim_calib.gripper.min_opening <= a.pose.opening <= sim_calib.gripper.max_opening
    assert not any(c["op"] == "joint_command" for c in robot.commands)  # plan only: nothing moved


def test_the_rules_choice_stands_when_feasible(sim_calib):
    a = attempt_pick(DryRunBackend(), _det([WIDE, WIDE], [0.5, 0.8]), _frame(), sim_calib, SelectionRule(), False,
                     plan_only=True)
    assert a.stage == PLANNED and a.selected.index == 1  # best score


class _Unreachable(DryRunBackend):
    """A dry run whose arm reaches nothing above or below the base xy points ``away`` (K, 2)."""

    def __init__(self, away) -> None:
        super().__init__()
        self.away = np.asarray(away, dtype=np.float64).reshape(-1, 2)

    def solve_ik(self, position, orientation):
        if np.any(np.linalg.norm(self.away - np.asarray(position)[:2], axis=1) < 1e-3):
            return None
        return super().solve_ik(position, orientation)


def test_a_grasp_out_of_the_arms_reach_falls_back_to_the_next(sim_calib):
    """Both grasps are feasible for the gripper; the first has no IK solution, so the runner-up is planned.
    With neither in reach, the pick stops at IK and nothing moved."""
    det = _det([WIDE, WIDE], [0.9, 0.6])
    xy = [attempt_pick(DryRunBackend(), _det([WIDE, WIDE], scores), _frame(), sim_calib, SelectionRule(), False,
                       plan_only=True).pose.position[:2] for scores in ([0.9, 0.6], [0.6, 0.9])]
    assert np.linalg.norm(xy[0] - xy[1]) > 0.005
    a = attempt_pick(_Unreachable(xy[:1]), det, _frame(), sim_calib, SelectionRule(), False, plan_only=True)
    assert a.stage == PLANNED and a.selected.index == 1
    np.testing.assert_allclose(a.pose.position[:2], xy[1])
    robot = _Unreachable(xy)
    none = attempt_pick(robot, det, _frame(), sim_calib, SelectionRule(), False)
    assert none.stage == NO_IK and "no IK solution" in none.reason and "nor any of the other 1" in none.reason
    assert none.plan is None and not any(c["op"] == "joint_command" for c in robot.commands)


def test_refused_when_no_grasp_is_feasible(sim_calib):
    robot = DryRunBackend()
    a = attempt_pick(robot, _det([NARROW, NARROW], [0.9, 0.6]), _frame(), sim_calib, SelectionRule(), False)
    assert a.stage == REFUSED and "outside the gripper range" in a.reason and "nor any of the other 1" in a.reason
    assert a.selected.index == 0 and not robot.commands


@pytest.mark.parametrize(
    ("width", "length", "opening", "refit"),
    [(0.012, 0.04, 0.032, TURNED), (0.012, 0.3, 0.032, None), (0.03, 0.05, 0.062, FITTED)],
)
def test_a_pick_every_grasp_of_which_is_refused_takes_one_fitted_to_the_object(sim_calib, width, length, opening,
                                                                               refit):
    """The service's only grasp closes across a 12 mm bar (under the 16 mm closed gap): the pipeline turns it a
    quarter turn and acts on it if the bar fits the gripper end to end, else refuses for the thin bar.  A grasp
    opened wider than the gripper on a 30 mm block is fitted to the block at its own angle."""
    calib = sim_calib
    t = calib.base_from_camera()
    height, closing = 0.015, 0.4
    middle = np.array([0.75, 0.33, calib.table_height + height])
    rect = grasp_pixels(calib, t, middle, closing, opening)
    det = GraspCandidates(frame_id=1, capture_time_ns=time.time_ns(), rects=rect[None], scores=np.array([0.9]),
                          width=640, height=480)
    frame = CapturedFrame(image=np.zeros((480, 640, 3), np.uint8), stamp_ns=time.time_ns(), frame_id=1,
                          depth=bar_depth(calib, t, middle, width, height, closing, length=length))
    off = calib.model_copy(update={"pick": calib.pick.model_copy(update={"refit": False})})
    a = attempt_pick(DryRunBackend(), det, frame, off, SelectionRule(), True, plan_only=True)
    assert a.stage == REFUSED  # pick.refit off: every grasp refused is the pick refused
    a = attempt_pick(DryRunBackend(), det, frame, calib, SelectionRule(), True, plan_only=True)
    if refit is None:
        assert a.stage == REFUSED and "closes to 16.0 mm" in a.reason
        return
    assert a.stage == PLANNED and a.selected.reason == refit and a.selected.index == 0
    assert a.pose.opening == pytest.approx(length if refit == TURNED else width, abs=0.003)


def test_stale_results_and_empty_selections_stop_before_anything(sim_calib):
    robot = DryRunBackend()
    stale = attempt_pick(robot, _det([WIDE], [0.9], age_s=60.0), _frame(), sim_calib, SelectionRule(), False)
    assert stale.stage == REFUSED and "stale grasp" in stale.reason
    none = attempt_pick(robot, _det([WIDE], [0.2]), _frame(), sim_calib, SelectionRule(min_score=0.5), False)
    assert none.stage == NO_GRASP and not robot.commands


class _Senses(DryRunBackend):
    """The dry run with a gripper whose state counts: it closes to 0 % and so holds nothing."""

    senses_grip = True


class _Holds(_Senses):
    """Fingers that stop on an object at 30 % when told to close."""

    def gripper_go(self, position: float, timeout_s: float = 5.0) -> None:
        super().gripper_go(max(position, 30.0), timeout_s)


def _same_answer(det: GraspCandidates):
    looks: list[int] = []

    def look():
        looks.append(1)
        return det, _frame()

    return look, looks


def test_a_pick_that_holds_nothing_is_retried_on_a_fresh_frame_with_another_grasp(sim_calib):
    assert sim_calib.pick.attempts == 3  # the sim cell's calibration
    robot = _Senses()
    robot.gripper_calibrate()
    robot.move_to_joints({n: 0.1 for n in robot.state().joints})  # the dry run's IK answers zeros: start elsewhere
    start = dict(robot.state().joints)
    robot.commands.clear()
    look, looks = _same_answer(_det([WIDE, WIDE], [0.9, 0.6]))
    attempts = pick_until_held(robot, look, sim_calib, SelectionRule(), use_depth=False)
    assert len(looks) == 3 and [a.stage for a in attempts] == [EXECUTED, EXECUTED, REFUSED]
    assert [a.selected.index for a in attempts] == [0, 1, 0]  # the failed grasp is passed over, then both
    assert attempts[0].failed_to_hold and "already failed" in attempts[2].reason
    home = [c for c in robot.commands if c["op"] == "joint_command" and c["command"] == list(start.values())]
    assert len(home) == 2  # back where the camera saw the table before each retry


def test_a_held_object_ends_the_pick_and_one_attempt_means_no_retry(sim_calib):
    look, looks = _same_answer(_det([WIDE], [0.9]))
    held = pick_until_held(_Holds(), look, sim_calib, SelectionRule(), use_depth=False)
    assert len(held) == 1 and held[0].report.held_after_lift and not held[0].failed_to_hold
    look, looks = _same_answer(_det([WIDE], [0.9]))
    one = sim_calib.model_copy(update={"pick": sim_calib.pick.model_copy(update={"attempts": 1})})
    once = pick_until_held(_Senses(), look, one, SelectionRule(), use_depth=False)
    assert len(looks) == 1 and once[0].failed_to_hold
    look, looks = _same_answer(_det([WIDE], [0.9]))
    dry = pick_until_held(DryRunBackend(), look, sim_calib, SelectionRule(), use_depth=False)
    assert len(looks) == 1 and dry[0].failed_to_hold  # a dry run's gripper state says nothing: no retry


def test_no_retry_after_a_stop_before_motion_or_without_a_frame(sim_calib):
    look, looks = _same_answer(_det([NARROW], [0.9]))
    refused = pick_until_held(_Senses(), look, sim_calib, SelectionRule(), use_depth=False)
    assert len(looks) == 1 and refused[0].stage == REFUSED
    assert pick_until_held(_Senses(), lambda: None, sim_calib, SelectionRule()) == []
