"""The ``robot`` CLI: check-calibration, pick and run, with clear errors and no motion on failure."""

from __future__ import annotations

import json
import logging
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from robot_testlib import CONFIGS, FakeDetector, serve

from grasp.framing import scale_for
from robot.cli import EXIT_CONFIG, EXIT_FAILED, EXIT_OK, EXIT_REFUSED, EXIT_ROBOT, EXIT_SERVICE, main
from robot.pose import project
from robot_emulator.rosbridge_server import RosbridgeServer

SIM_YAML = str(CONFIGS / "sim_fixed_camera.yaml")


def _with_pixels(tmp_path, calib, offset_px: float) -> str:
    data = yaml.safe_load(Path(SIM_YAML).read_text())
    base = np.array([cp.base for cp in calib.check_points])
    pix = project(calib.camera, calib.base_from_camera(), base)
    rng = np.random.default_rng(0)
    pix = pix + rng.normal(0, 0.3, pix.shape) + offset_px
    data["check_points"] = [
        {"name": cp.name, "base": list(cp.base), "pixel": [float(u), float(v)]}
        for cp, (u, v) in zip(calib.check_points, pix, strict=True)
    ]
    path = tmp_path / "cal.yaml"
    path.write_text(yaml.safe_dump(data))
    return str(path)


def test_check_calibration_reports_errors(tmp_path, sim_calib, capsys):
    assert main(["check-calibration", "--config", _with_pixels(tmp_path, sim_calib, 0.0)]) == EXIT_OK
    out = json.loads(capsys.readouterr().out)
    assert out["ok"] and out["max_error_px"] < 1.5 and out["max_backprojection_error_m"] < 1e-3
    assert len(out["points"]) == len(sim_calib.check_points)
    assert main(["check-calibration", "--config", _with_pixels(tmp_path, sim_calib, 8.0)]) == EXIT_FAILED
    out = json.loads(capsys.readouterr().out)
    assert not out["ok"] and out["mean_error_px"] > 10


def test_bad_calibration_is_a_clear_error(tmp_path, caplog):
    assert main(["check-calibration", "--config", str(tmp_path / "none.yaml")]) == EXIT_CONFIG
    assert "cannot read calibration" in caplog.text
    (tmp_path / "x.yaml").write_text("camera: {}\n")
    assert main(["pick", "--config", str(tmp_path / "x.yaml"), "--service", "127.0.0.1:1"]) == EXIT_CONFIG
    assert "invalid calibration" in caplog.text


@pytest.mark.parametrize("flag,value,field", [("--attempts", "0", "attempts"),
                                              ("--carry-speed-ratio", "1.5", "carry_speed_ratio")])
def test_a_pick_flag_outside_its_range_is_a_clear_error(caplog, flag, value, field):
    argv = ["pick", "--config", SIM_YAML, "--service", "127.0.0.1:1", flag, value]
    assert main(argv) == EXIT_CONFIG
    assert f"pick: {field}:" in caplog.text


@pytest.mark.parametrize(("flags", "refit"), [([], True), (["--no-refit"], False), (["--refit"], True)])
def test_the_refit_flag_overrides_the_calibration(sim_calib, flags, refit):
    from robot.cli import _with_pick_flags, build_parser

    args = build_parser().parse_args(["pick", "--config", SIM_YAML, *flags])
    assert sim_calib.pick.refit  # the simulated cell ships refitted grasps on
    assert _with_pick_flags(sim_calib, args).pick.refit is refit


def test_the_fingers_are_a_what_if_for_the_simulated_cell_only(sim_calib, caplog):
    from robot.calibration import CalibrationError
    from robot.cli import _with_fingers, build_parser

    def parse(*flags):
        return build_parser().parse_args(["pick", "--config", SIM_YAML, *flags])

    g = _with_fingers(sim_calib, parse("--sim", "--finger-gap", "0", "--tip-clearance", "0.002")).gripper
    assert (g.min_opening, g.max_opening) == (0.0, pytest.approx(0.0416))  # the travel is kept
    assert g.table_clearance == 0.002 and g.finger_depth == sim_calib.gripper.finger_depth
    assert _with_fingers(sim_calib, parse("--sim")) == sim_calib
    with pytest.raises(CalibrationError, match="give --sim"):
        _with_fingers(sim_calib, parse("--finger-gap", "0"))
    with pytest.raises(CalibrationError, match="gripper: table_clearance:"):
        _with_fingers(sim_calib, parse("--sim", "--tip-clearance", "-0.01"))
    assert main(["pick", "--config", SIM_YAML, "--service", "127.0.0.1:1", "--finger-gap", "0"]) == EXIT_CONFIG
    assert "what-ifs for the simulated cell" in caplog.text


@pytest.fixture
def images(tmp_path):
    d = tmp_path / "frames"
    d.mkdir()
    for i in range(8):  # run skips frames captured while the arm moved: keep some in reserve
        img = np.full((480, 640, 3), 90 + 10 * i, np.uint8)
        cv2.imwrite(str(d / f"f{i}.png"), img)
    return str(d)


def _centre_grasp(rgb):
    h, w = rgb.shape[:2]
    return [(w / 2, h / 2, w / 8, h / 12, 0.4, 0.8)]


@pytest.fixture
def centre_service():
    servicer = FakeDetector(grasps=_centre_grasp)
    server, port = serve(servicer)
    yield servicer, f"127.0.0.1:{port}"
    server.stop(grace=None)


def test_service_unavailable_means_no_motion(images, caplog, monkeypatch):
    monkeypatch.setenv("ROBOT_CONNECT_TIMEOUT_S", "0.5")
    code = main(["pick", "--config", SIM_YAML, "--service", "127.0.0.1:1", "--source", images])
    assert code == EXIT_SERVICE
    assert "grasp service unavailable" in caplog.text and "nothing moved" in caplog.text


def test_pick_dry_run_from_image_directory(images, centre_service, capsys, caplog):
    _, target = centre_service
    caplog.set_level(logging.INFO)
    assert main(["pick", "--config", SIM_YAML, "--service", target, "--source", images]) == EXIT_OK
    out = json.loads(capsys.readouterr().out)
    assert out["moved"] and out["pick"]["ok"]
    assert out["pose"]["frame_id"] == "base" and 0.016 < out["pose"]["opening_m"] < 0.0576
    assert "dry-run" in caplog.text and "joint_command" in caplog.text
    assert main(["pick", "--config", SIM_YAML, "--service", target, "--source", images, "--plan-only"]) == EXIT_OK
    assert json.loads(capsys.readouterr().out)["moved"] is False


def test_pick_sends_the_calibrations_frame_scale_unless_given(images, centre_service, sim_calib):
    servicer, target = centre_service
    servicer.scales.clear()
    assert main(["pick", "--config", SIM_YAML, "--service", target, "--source", images, "--plan-only"]) == EXIT_OK
    assert main(["pick", "--config", SIM_YAML, "--service", target, "--source", images, "--plan-only",
                 "--scale", "0.5"]) == EXIT_OK
    derived = scale_for(sim_calib.table_metres_per_pixel())
    assert servicer.scales == [pytest.approx(derived, rel=1e-6), pytest.approx(0.5)]
    assert 0.30 < derived < 0.33  # 0.3 m above the table: 2.2x finer pixels than Cornell's


def test_nothing_qualifies_refuses(images, centre_service, caplog):
    _, target = centre_service
    code = main(
        ["pick", "--config", SIM_YAML, "--service", target, "--source", images, "--select", "box", "--box", "0,0,20,20"]
    )
    assert code == EXIT_REFUSED
    assert "no grasp qualifies" in caplog.text and "nothing moved" in caplog.text
    assert "joint_command" not in caplog.text


def test_robot_unavailable(images, centre_service, caplog, monkeypatch):
    monkeypatch.setenv("ROBOT_CONNECT_TIMEOUT_S", "0.5")
    _, target = centre_service
    code = main(
        [
            "pick",
            "--config",
            SIM_YAML,
            "--service",
            target,
            "--source",
            images,
            "--backend",
            "rosbridge",
            "--rosbridge",
            "127.0.0.1:1",
        ]
    )
    assert code == EXIT_ROBOT and "robot unavailable" in caplog.text


def test_run_loop_picks_on_fresh_results(images, centre_service, capsys):
    servicer, target = centre_service
    code = main(["run", "--config", SIM_YAML, "--service", target, "--source", images, "--max-picks", "2"])
    assert code == EXIT_OK
    lines = [json.loads(line) for line in capsys.readouterr().out.strip().splitlines()]
    assert lines[-1] == {"picks": 2}
    assert all(line["pick"]["ok"] for line in lines[:-1])
    assert servicer.streams == 1


def test_pick_over_rosbridge_with_ros_camera(tmp_path, centre_service, capsys):
    _, target = centre_service
    data = yaml.safe_load(Path(SIM_YAML).read_text())
    data["camera"].update(width=64, height=48, fx=57.941, fy=57.941, cx=32.0, cy=24.0)  # same field of view
    cal = tmp_path / "ros.yaml"
    cal.write_text(yaml.safe_dump(data))
    with RosbridgeServer() as server:
        server.baxter.object_percent["left"] = 20.0
        code = main(
            [
                "pick",
                "--config",
                str(cal),
                "--service",
                target,
                "--backend",
                "rosbridge",
                "--rosbridge",
                f"127.0.0.1:{server.port}",
                "--source",
                "ros",
            ]
        )
        assert code == EXIT_OK
        out = json.loads(capsys.readouterr().out)
        assert out["pick"]["holding"]
        assert server.baxter.enabled and server.protocol_errors == []
        assert sum(1 for t, _ in server.baxter.log if t == "left/gripper_command") == 3


def test_flags_map_onto_the_one_settings_object(monkeypatch):
    from robot.cli import build_parser, settings_from_flags
    from robot.streaming import StreamSettings

    monkeypatch.setenv("ROBOT_SERVICE", "cell:50051")
    args = ["pick", "--config", SIM_YAML, "--no-depth", "--min-score", "0.4", "--centroid", "10,20"]
    s = settings_from_flags(build_parser().parse_args(args))
    assert s.service == "cell:50051" and not s.use_depth and s.min_score == 0.4 and s.centroid == (10.0, 20.0)
    assert s.select == "best" and s.scale == 0.0  # defaults stated once, in RobotSettings
    defaults = settings_from_flags(build_parser().parse_args(["pick", "--config", SIM_YAML]))
    assert defaults.use_depth and defaults.min_score == 0.0
    stream = defaults.stream_settings()
    assert stream.detect_timeout_s == StreamSettings().detect_timeout_s == defaults.detect_timeout_s
    assert stream.connect_timeout_s == StreamSettings().connect_timeout_s and stream.object == ""
