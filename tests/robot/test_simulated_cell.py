"""The simulated Baxter: URDF from example-robot-data, camera vs calibration, the whole --sim loop."""

from __future__ import annotations

import importlib.util
import json

import numpy as np
import pytest
from robot_testlib import CONFIGS, FakeDetector, mask_grasp, serve

from robot.cli import EXIT_CONFIG, EXIT_OK, main

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(importlib.util.find_spec("pybullet") is None, reason="pybullet (sim extra) not installed"),
]
SIM_YAML = str(CONFIGS / "sim_fixed_camera.yaml")


def test_baxter_urdf_loads_with_sdk_joint_names(sim_calib):
    from robot.backends.base import joint_names
    from sim.cell import SimBaxter, SimWorld

    world = SimWorld(sim_calib)
    try:
        assert set(joint_names("left")) | set(joint_names("right")) <= set(world.joint_index)
        robot = SimBaxter(world)
        target = np.array([0.75, 0.32, -0.10])
        sol = robot.solve_ik(target, np.array([0.0, 1.0, 0.0, 0.0]))
        assert sol is not None and robot.move_to_joints(sol)
        np.testing.assert_allclose(robot.endpoint_pose()[0], target, atol=0.01)
        assert robot.solve_ik(np.array([2.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0, 0.0])) is None
        robot.go_home()  # out of the camera's view
        rgb, depth, _ = world.render()
        assert rgb.shape == (480, 640, 3) and depth.shape == (480, 640)
        # the table under the optical axis is where the calibration says it is
        t = sim_calib.base_from_camera()
        expected = (sim_calib.table_height - t[2, 3]) / t[2, 2]  # optical-axis depth to the table plane
        assert float(depth[240, 320]) == pytest.approx(expected, abs=2e-3)
    finally:
        world.close()


@pytest.mark.parametrize("gap", [0.016, 0.0])
def test_the_simulated_fingers_close_to_the_calibrations_gap(sim_calib, gap):
    """The URDF's fingers close to 16 mm; a calibration that closes to 0 mounts them 8 mm closer each, as a
    finger set of another width would, and a range the fingers' travel cannot give is refused."""
    from robot.backends.base import RobotError
    from sim.cell import SimWorld
    from sim.cell.world import FINGER_TRAVEL_M

    g = sim_calib.gripper
    calib = sim_calib.model_copy(update={"gripper": g.model_copy(
        update={"min_opening": gap, "max_opening": gap + g.max_opening - g.min_opening})})
    world = SimWorld(calib)
    try:
        p, tips = world.p, [world.link_index[f"l_gripper_{s}_finger_tip"] for s in "lr"]
        for q, opening in ((0.0, calib.gripper.min_opening), (FINGER_TRAVEL_M, calib.gripper.max_opening)):
            p.resetJointState(world.robot, world.joint_index["l_gripper_l_finger_joint"], q)
            p.resetJointState(world.robot, world.joint_index["l_gripper_r_finger_joint"], -q)
            closest = p.getClosestPoints(world.robot, world.robot, 1.0, linkIndexA=tips[0], linkIndexB=tips[1])
            assert min(c[8] for c in closest) == pytest.approx(opening, abs=0.0005)
    finally:
        world.close()
    wrong = sim_calib.model_copy(update={"gripper": g.model_copy(update={"max_opening": 0.08})})
    with pytest.raises(RobotError, match="travel 41.7 mm"):
        SimWorld(wrong)


def test_check_calibration_in_simulation(capsys):
    assert main(["check-calibration", "--config", SIM_YAML, "--sim", "--tolerance-px", "3"]) == EXIT_OK
    out = json.loads(capsys.readouterr().out)
    assert out["ok"] and out["max_backprojection_error_m"] < 0.003


def test_sim_pick_loop_with_an_oracle_service(capsys):
    servicer = FakeDetector(grasps=mask_grasp)
    server, port = serve(servicer)
    try:
        code = main(
            [
                "pick",
                "--sim",
                "--config",
                SIM_YAML,
                "--service",
                f"127.0.0.1:{port}",
                "--trials",
                "3",
                "--objects",
                "cubes",
                "--seed",
                "3",
            ]
        )
    finally:
        server.stop(grace=None)
    assert code == EXIT_OK
    summary = json.loads(capsys.readouterr().out)
    assert summary["trials"] == 3 and servicer.frames == 3
    assert summary["successes"] >= 2, summary["records"]
    assert summary["success_rate"] == pytest.approx(summary["successes"] / 3, abs=1e-4)
    outcomes = {"lifted", "dropped", "missed", "refused", "no_ik", "motion_failed", "no_grasp", "service_error"}
    assert all(r["outcome"] in outcomes for r in summary["records"])


def test_a_missed_pick_is_retried_on_a_fresh_frame(capsys):
    answers: list[int] = []

    def beside_then_on(rgb: np.ndarray) -> list[tuple[float, ...]]:
        """Every trial's first answer: the oracle's grasp moved its own width and a half along the jaws, off
        the cube; every retry: the oracle's grasp."""
        answers.append(1)
        g = mask_grasp(rgb)
        if len(answers) % 2 == 0 or not g:
            return g
        cx, cy, w, h, theta, score = g[0]
        return [(cx + 1.5 * w * np.sin(theta), cy + 1.5 * w * np.cos(theta), w, h, theta, score)]

    server, port = serve(FakeDetector(grasps=beside_then_on))
    try:  # the table plane, not depth: the held-width check would refuse the grasp on air before any motion
        argv = ["pick", "--sim", "--config", SIM_YAML, "--service", f"127.0.0.1:{port}", "--trials", "2",
                "--objects", "cubes", "--seed", "3", "--no-depth", "--attempts", "2"]
        assert main(argv) == EXIT_OK
    finally:
        server.stop(grace=None)
    summary = json.loads(capsys.readouterr().out)
    assert summary["attempts"] == 2 and summary["first_attempt_successes"] == 0 and summary["successes"] == 2
    for r in summary["records"]:
        assert r["first_outcome"] == "missed" and r["outcome"] == "lifted", r
        assert [a["outcome"] for a in r["attempts"]] == ["missed", "lifted"]
    assert summary["attempts_mean"] == 2.0


@pytest.mark.parametrize("pool,ids", [("validation", range(800, 900)), ("held-out", range(900, 1000))])
def test_sim_picks_draw_objects_from_the_named_pool(capsys, pool, ids):
    servicer = FakeDetector(grasps=mask_grasp)
    server, port = serve(servicer)
    try:
        argv = ["pick", "--sim", "--config", SIM_YAML, "--service", f"127.0.0.1:{port}", "--trials", "2",
                "--objects", pool, "--seed", "5", "--plan-only"]
        assert main(argv) == EXIT_OK
    finally:
        server.stop(grace=None)
    summary = json.loads(capsys.readouterr().out)
    assert summary["objects"] == f"random_urdfs {ids.start}-{ids.stop - 1} ({pool})"
    assert all(int(r["object"].split("/")[1]) in ids for r in summary["records"])


def test_an_unknown_pool_is_refused_before_the_service_is_asked(caplog):
    argv = ["pick", "--sim", "--config", SIM_YAML, "--service", "127.0.0.1:1", "--objects", "ycb"]
    assert main(argv) == EXIT_CONFIG  # nothing listens at port 1: asking the service would be EXIT_SERVICE
    assert "--objects: objects must be one of held-out, validation, cubes, got 'ycb'" in caplog.text


def test_hand_camera_renders_from_the_endpoint_pose():
    from robot.calibration import load_calibration
    from robot.pose import backproject_plane, project
    from sim.cell import SimBaxter, SimWorld

    calib = load_calibration(CONFIGS / "baxter_left_hand_camera.yaml")
    world = SimWorld(calib)
    try:
        SimBaxter(world).go_home()  # the vision pose above the table
        rgb, depth, endpoint = world.render()
        assert endpoint is not None and rgb.shape == (400, 640, 3)
        t = calib.base_from_camera(endpoint)
        np.testing.assert_allclose(t, world.camera_pose())
        # a table point seen at the image centre lies at the rendered depth along the optical axis
        cam = calib.camera
        centre = backproject_plane(cam, t, np.array([[cam.cx, cam.cy]]), calib.table_height)[0]
        expected = float((np.linalg.inv(t) @ np.append(centre, 1.0))[2])
        assert float(depth[int(cam.cy), int(cam.cx)]) == pytest.approx(expected, abs=3e-3)
        np.testing.assert_allclose(project(cam, t, centre[None])[0], [cam.cx, cam.cy], atol=1e-6)
    finally:
        world.close()
