"""``robot pick --sim --object/--say``: tool scenes in the simulated Baxter cell (fake and real service)."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys

import numpy as np
import pytest
from robot_testlib import CONFIGS, FakeDetector, serve
from test_service_integration import MODELS, service_target  # noqa: F401 (the real service fixture)

from grasp import manifest
from robot.cli import EXIT_OK, EXIT_REFUSED, main

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(importlib.util.find_spec("pybullet") is None, reason="pybullet (sim extra) not installed"),
]
SIM_YAML = str(CONFIGS / "sim_fixed_camera.yaml")
RUN_TIMEOUT_S = 300

DETECTOR = manifest.load(MODELS).path("objdet") if manifest.has_manifest(MODELS) else None  # the shipped one
needs_detector = pytest.mark.skipif(
    DETECTOR is None or importlib.util.find_spec("onnxruntime") is None,
    reason="needs the shipped detector (models/manifest.json) and the serve extra",
)


def test_scene_on_the_cell_table_is_in_view_and_registered(sim_calib):
    from sim.cell import SimBaxter, SimWorld
    from sim.cell.tools import place_tool_scene
    from sim.tool_scenes import ToolWorld, make_tool_scene, scene_seed

    world, tools = SimWorld(sim_calib), ToolWorld()
    try:
        SimBaxter(world)
        spec = make_tool_scene(tools, scene_seed("heldout", 100_007))
        placed = place_tool_scene(world, spec)
        assert placed and any(o.cls for o in placed)
        seg = world.segmentation()
        for o in placed:
            assert np.count_nonzero(seg == o.body) > 0  # seen by the cell's camera
            assert o.rest_z > sim_calib.table_height - 0.01  # resting on the cell's table
        assert {o.body for o in placed} == {s.body for s in world.objects}
        world.clear_objects()
        assert not np.isin(world.segmentation(), [o.body for o in placed]).any()
    finally:
        tools.close()
        world.close()


def test_not_found_warns_and_never_moves(capsys):
    servicer = FakeDetector(grasps=lambda rgb: [(320.0, 240.0, 40.0, 20.0, 0.0, 0.9)])
    original = servicer._result

    def not_found(frame):
        result = original(frame)
        del result.grasps[:]
        result.found = False
        return result

    servicer._result = not_found
    server, port = serve(servicer)
    try:
        code = main(
            ["pick", "--sim", "--config", SIM_YAML, "--service", f"127.0.0.1:{port}", "--object", "wrench",
             "--trials", "2", "--absent", "0.5", "--seed", "3"]
        )  # fmt: skip
    finally:
        server.stop(grace=None)
    assert code == EXIT_OK
    captured = capsys.readouterr()
    summary = json.loads(captured.out)
    assert summary["object"] == "wrench" and summary["trials"] == 2
    for r in summary["records"]:
        assert r["outcome"] == "not_found" and r["moved"] is False and r["lifted"] == []
        assert ("wrench" in r["on_table"]) == r["present"]
    assert captured.err.count("WARNING: trial") == 2 and "no wrench on the table" in captured.err


def test_a_tool_the_simulation_cannot_build_is_refused(fake_service, caplog):
    _, target = fake_service
    code = main(["pick", "--sim", "--config", SIM_YAML, "--service", target, "--object", "banana", "--trials", "1"])
    assert code == EXIT_REFUSED and "the simulation has no 'banana'" in caplog.text


@needs_detector
def test_fetch_the_hammer_with_the_real_service(service_target, tmp_path):  # noqa: F811
    report = tmp_path / "report.json"
    out = subprocess.run(
        [sys.executable, "-m", "robot.cli", "pick", "--sim", "--config", SIM_YAML, "--service", service_target,
         "--say", "give me the hammer", "--trials", "4", "--absent", "0.25", "--seed", "0", "--report", str(report)],
        capture_output=True,
        text=True,
        timeout=RUN_TIMEOUT_S,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr[-3000:]
    summary = json.loads(out.stdout)
    assert json.loads(report.read_text()) == summary
    assert summary["object"] == "hammer" and summary["trials"] == 4 and summary["model_version"]
    records = summary["records"]
    assert {r["scene"] for r in records} <= set(range(100_000, 101_000))  # held-out tool scenes
    delivered = [r for r in records if r["outcome"] == "delivered"]
    assert delivered, records  # this seed's run hands over the hammer at least once
    for r in records:
        assert r["present"] == ("hammer" in r["on_table"])
        if r["outcome"] == "delivered":
            assert r["present"] and "hammer" in r["lifted"] and r["moved"]
        if r["outcome"] == "wrong_object":
            assert "hammer" not in r["lifted"]
        if r["outcome"] == "not_found":
            assert not r["moved"] and not r["lifted"]
    absent = [r for r in records if not r["present"]]
    assert absent and all(r["outcome"] == "not_found" and not r["moved"] for r in absent), absent
    assert out.stderr.count("WARNING: trial") == sum(r["outcome"] == "not_found" for r in records)


def _validation_frame(sim_calib, scene: int):
    """Validation tool scene ``scene`` on the cell's table: (classes placed, the camera's RGB frame, tool boxes)."""
    from sim.cell import SimWorld
    from sim.cell.tool_frames import tool_boxes
    from sim.cell.tools import place_tool_scene
    from sim.tool_scenes import ToolWorld, make_tool_scene, scene_seed

    world, tools = SimWorld(sim_calib), ToolWorld()
    try:
        placed = place_tool_scene(world, make_tool_scene(tools, scene_seed("heldout", scene)))
        return [o.cls for o in placed], world.render()[0], tool_boxes(world, placed)
    finally:
        tools.close()
        world.close()


def _shipped_detector(sim_calib):
    """The shipped detector and the frame scale the service gives it for the cell's camera."""
    from grasp.framing import DEFAULT_SCALE, scale_for
    from grasp.objdet_post import OnnxObjectDetector

    det = OnnxObjectDetector(DETECTOR)
    return det, det.info.frame_scale(scale_for(sim_calib.table_metres_per_pixel()), DEFAULT_SCALE)


@needs_detector
def test_the_detectors_threshold_keeps_an_absent_tool_from_moving_the_arm(
    service_target, sim_calib, tmp_path, caplog  # noqa: F811
):
    # validation scene 50311 shows pliers and no file; the shipped detector (v6) calls them a file at ~0.37 (v5:
    # 0.61): found at the old 0.25, below the file's threshold chosen on the validation scenes (0.52) -> refused,
    # nothing moves
    import cv2

    placed, rgb, _ = _validation_frame(sim_calib, 50_311)
    assert "file" not in placed and "pliers" in placed
    det, scale = _shipped_detector(sim_calib)
    assert scale is not None  # the shipped detector states its object scale
    assert "file" in det.detect(rgb, conf=0.25, scale=scale).names  # a false one above the old threshold
    assert "file" not in det.detect(rgb, scale=scale).names  # ... but below the detector's own
    (tmp_path / "frames").mkdir()
    cv2.imwrite(str(tmp_path / "frames" / "0.png"), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    code = main(["pick", "--config", SIM_YAML, "--service", service_target, "--source", str(tmp_path / "frames"),
                 "--object", "file"])  # fmt: skip
    assert code == EXIT_REFUSED
    assert "no file on the table" in caplog.text and "nothing moved" in caplog.text
    assert "joint_command" not in caplog.text


@needs_detector
def test_a_screwdriver_cut_by_the_frames_edge_is_a_screwdriver(sim_calib):
    # validation scene 50129: a screwdriver whose handle lies out of view. objdet v4 called its shaft a spanner at
    # 0.92, which set the spanner's threshold to 0.93; v5 was fine-tuned on tools cut by the frame's edge
    _, rgb, boxes = _validation_frame(sim_calib, 50_129)
    assert [cls for cls, _ in boxes] == ["screwdriver"] and boxes[0][1][0] == 0  # cut by the left edge
    det, scale = _shipped_detector(sim_calib)
    found = det.detect(rgb, scale=scale)
    assert found.names == ["screwdriver"], list(zip(found.names, found.scores, strict=True))
    assert det.info.conf_of("spanner") < 0.9  # no longer raised by this frame


@needs_detector
def test_pliers_beside_a_hammer_are_pliers_not_a_file(sim_calib):
    # validation scene 50390: pliers beside a hammer. objdet v5 saw a file in them at 0.84, which set the file's
    # threshold to 0.85; v6, the same weights averaged over the eight symmetries of the input, finds the pliers
    from grasp.onnx_contract import SYMMETRIES_KEY, open_session

    placed, rgb, _ = _validation_frame(sim_calib, 50_390)
    assert sorted(placed) == ["hammer", "pliers"]
    meta = open_session(DETECTOR).get_modelmeta().custom_metadata_map
    assert len(json.loads(meta[SYMMETRIES_KEY])) == 8
    det, scale = _shipped_detector(sim_calib)
    found = det.detect(rgb, scale=scale)
    assert sorted(found.names) == ["hammer", "pliers"], list(zip(found.names, found.scores, strict=True))
    assert det.info.conf_of("file") < 0.6  # no longer raised by this frame
