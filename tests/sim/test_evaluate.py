"""sim.evaluate and sim.planners: a tiny real ONNX model (file and over HTTP) and the baselines, executed."""

from __future__ import annotations

import json
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from urllib.parse import parse_qs, urlparse

import cv2
import numpy as np
import pytest

from grasp import manifest
from grasp.geometry import angle_diff, to_corners
from grasp.postprocess import grasps_to_json
from sim.cli import main
from sim.evaluate import CLUTTER_FACTOR, EvaluateConfig, eval_scenes, run_evaluation, validation_sweep
from sim.objects import parse_objects
from sim.planners import (
    HeuristicPlanner,
    ModelPlanner,
    OnnxModel,
    RandomPlanner,
    ServiceModel,
    mask_heuristic,
)
from sim.scene import make_scene

N_SINGLE, N_CLUTTER, N_OBJECTS = 2, 1, 3


@pytest.fixture(scope="module")
def evaluation(tiny_model, tmp_path_factory):
    out = tmp_path_factory.mktemp("eval")
    argv = [
        "evaluate",
        "--model",
        str(tiny_model),
        "--single",
        str(N_SINGLE),
        "--clutter",
        str(N_CLUTTER),
        "--min-objects",
        str(N_OBJECTS),
        "--max-objects",
        str(N_OBJECTS),
        "--out",
        str(out),
        "--quiet",
    ]
    assert main(argv) == 0
    return out, json.loads((out / "results.json").read_text())


def test_evaluate_reports_rates_for_model_and_baselines(evaluation):
    out, res = evaluation
    assert set(res["single"]) == set(res["clutter"]) == {"tiny", "random", "heuristic"}
    assert res["model"]["metadata"]["model_name"] == "tiny"
    for name in ("tiny", "random", "heuristic"):
        single, clutter = res["single"][name], res["clutter"][name]
        assert single["attempts"] == N_SINGLE
        assert single["success_rate"] == single["successes"] / N_SINGLE
        assert clutter["objects"] == N_OBJECTS * N_CLUTTER
        assert 1 <= clutter["attempts"] <= CLUTTER_FACTOR * clutter["objects"]
        assert clutter["clearance_rate"] == clutter["picked"] / clutter["objects"]
        assert clutter["picked"] + clutter["lost"] <= clutter["objects"]
        rows = [a for a in res["attempts"] if a["planner"] == name]
        assert len(rows) == single["attempts"] + clutter["attempts"]
        assert sum(a["success"] for a in rows if a["setting"] == "clutter") <= clutter["picked"]
        for setting in ("single", "clutter"):
            sheet = cv2.imread(str(out / f"sheet_{name}_{setting}.png"))
            assert sheet is not None and sheet.shape[0] >= 100
    # the baselines see the same scenes: identical first views -> same object counts per attempt 0
    firsts = {(a["setting"], a["scene"]): a["objects_left"] for a in res["attempts"] if a["attempt"] == 0}
    assert firsts[("clutter", 0)] == N_OBJECTS


def test_heuristic_beats_random_on_single_objects(tmp_path):
    """Lenient single objects: the privileged heuristic lifts (nearly) everything, random rectangles less."""
    cfg = EvaluateConfig(single_scenes=6, clutter_scenes=0, objects="0-899", physics="lenient", seed=7)
    res = run_evaluation(cfg, [HeuristicPlanner(), RandomPlanner()], tmp_path, progress=False)
    assert res["single"]["heuristic"]["success_rate"] >= 5 / 6
    assert res["single"]["heuristic"]["success_rate"] > res["single"]["random"]["success_rate"]


def test_validation_sweep_runs_the_planners_on_validation_objects(tmp_path):
    """The sweeps' shared helper: the rates of a plain run on objects 800-899, one row per planner."""
    planners = [HeuristicPlanner(), RandomPlanner()]
    rows = validation_sweep(planners, tmp_path / "sweep", seed=3, single=3, clutter=1)
    cfg = EvaluateConfig(single_scenes=3, clutter_scenes=1, objects="800-899", seed=3)
    res = run_evaluation(cfg, planners, tmp_path / "plain", progress=False)
    assert set(rows) == {"heuristic", "random"}
    for name, row in rows.items():
        assert row == {"single": res["single"][name]["success_rate"],
                       "clutter_attempts": res["clutter"][name]["attempt_success_rate"]}
    assert json.loads((tmp_path / "sweep" / "results.json").read_text())["config"]["objects"] == "800-899"


class _GraspHandler(BaseHTTPRequestHandler):
    """``POST /grasps`` answering like the grasp service (PNG body; model, top_k, scale) via OnnxModel."""

    model: OnnxModel
    seen: list[dict]

    def do_POST(self):  # noqa: N802 (http.server API)
        url = urlparse(self.path)
        body = self.rfile.read(int(self.headers["Content-Length"]))
        self.seen.append(
            {"path": url.path, "query": parse_qs(url.query), "type": self.headers["Content-Type"]}
        )
        bgr = cv2.imdecode(np.frombuffer(body, np.uint8), cv2.IMREAD_COLOR)
        ranked = self.model.predict(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))
        data = json.dumps(
            {
                "model": "tiny",
                "image": {"width": bgr.shape[1], "height": bgr.shape[0]},
                "grasps": grasps_to_json(ranked.rects, ranked.scores),
            }
        ).encode()
        self.send_response(200)
        self.send_header("Content-Type", "application/json")
        self.send_header("Content-Length", str(len(data)))
        self.end_headers()
        self.wfile.write(data)

    def log_message(self, *args):  # keep the test output clean
        pass


def test_service_planner_matches_onnx_planner(world, tiny_model):
    model = OnnxModel(tiny_model)
    handler = type("H", (_GraspHandler,), {"model": model, "seen": []})
    server = ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        spec = make_scene(world, 3, parse_objects("0-899"), 2)
        world.build(spec)
        obs = world.render()
        rng = np.random.default_rng(0)
        local = ModelPlanner(model).plan(obs, rng)
        remote = ModelPlanner(ServiceModel(f"http://127.0.0.1:{server.server_port}")).plan(obs, rng)
    finally:
        server.shutdown()
        server.server_close()
        thread.join()
    np.testing.assert_allclose(remote, local, atol=1e-6)
    (req,) = handler.seen
    assert req["path"] == "/grasps" and req["type"] == "image/png"
    assert req["query"]["model"] == [manifest.load().default]  # the shipped manifest's, "multi" today
    assert float(req["query"]["scale"][0]) == pytest.approx(1.0)


def test_mask_heuristic_geometry():
    """Opening along the short side of a rotated bar, centred on it."""
    mask = np.zeros((120, 120), np.uint8)
    bar = np.array([60.5, 50.5, 20.0, 70.0, np.deg2rad(25)])  # opening 20 px along 25 degrees
    cv2.fillConvexPoly(mask, np.round(to_corners(bar)[0] - 0.5).astype(np.int32), 1)
    rect = mask_heuristic(mask.astype(bool))
    assert abs(rect[0] - bar[0]) < 1 and abs(rect[1] - bar[1]) < 1
    assert angle_diff(rect[4], bar[4]) < np.deg2rad(3)
    assert rect[2] == pytest.approx(bar[2] + 4, abs=2)


def test_object_scale_draws_the_same_scenes_with_scaled_objects(world):
    base = EvaluateConfig(single_scenes=2, clutter_scenes=0, seed=4)
    big = EvaluateConfig(single_scenes=2, clutter_scenes=0, seed=4, object_scale=(2.0, 2.0))
    (a, _), (b, _) = eval_scenes(world, base), eval_scenes(world, big)
    assert [o.key for s in a for o in s.objects] == [o.key for s in b for o in s.objects]
    for sa, sb in zip(a, b, strict=True):
        for oa, ob in zip(sa.objects, sb.objects, strict=True):
            assert ob.scale == pytest.approx(2 * oa.scale)
    with pytest.raises(ValueError, match="object scale"):
        EvaluateConfig(object_scale=(2.0, 1.0)).validate()
