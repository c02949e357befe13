"""Object-conditioned grasping through the real service: POST /grasps?object=, GET /objects, gRPC, metrics.

The models folder holds untrained stand-in grasp models and a detector built with onnx.helper (our
layout, boxes fixed, scores = constants x image mean / 255), so the answer can be computed here too.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import grpc
import httpx
import numpy as np
import onnx
import pytest
from onnx import TensorProto, helper, numpy_helper
from service_testlib import Running, encode, make_settings, running

from grasp.objdet_post import ObjectBoxes
from grasp.objects import shrink_box
from grasp_rpc.v1 import grasp_pb2, grasp_pb2_grpc
from service.engine import DETECTOR, read_model_info
from service.standin import OBJECT_SCALE, write_standin_models

CLASSES = ["hammer", "pliers", "wrench"]
DET_SIZE = 128
# detector-input boxes (x0, y0, x1, y1) and class scores; a 256 x 256 frame maps them x2
BOXES = np.array([[8, 8, 72, 72], [70, 70, 120, 120], [10, 80, 40, 110]], np.float32)
SCORES = np.array([[0.05, 0.9, 0.0], [0.1, 0.7, 0.0], [0.8, 0.1, 0.0]], np.float32)
FRAME = 256
SCALE = 224 / FRAME  # the whole frame into the grasp network
ROBOT_CONFIGS = Path(__file__).resolve().parents[2] / "robot" / "configs"


def build_detector(path: Path, extra: dict[str, str] | None = None) -> Path:
    """The stand-in detector (``extra``: more metadata, e.g. ``conf_threshold``, ``object_scale``)."""
    nodes = [
        helper.make_node("ReduceMean", ["image"], ["mean"], axes=[1, 2, 3], keepdims=1),
        helper.make_node("Div", ["mean", "full"], ["level4"]),
        helper.make_node("Squeeze", ["level4", "ax"], ["level"]),
        helper.make_node("Mul", ["s", "level"], ["scores"]),
        helper.make_node("Mul", ["level", "zero"], ["z"]),
        helper.make_node("Add", ["b", "z"], ["boxes"]),
    ]
    inits = [
        numpy_helper.from_array(BOXES[None], "b"),
        numpy_helper.from_array(SCORES[None], "s"),
        numpy_helper.from_array(np.array(255.0, np.float32), "full"),
        numpy_helper.from_array(np.array([3], np.int64), "ax"),
        numpy_helper.from_array(np.array(0.0, np.float32), "zero"),
    ]
    graph = helper.make_graph(
        nodes, "detector",
        [helper.make_tensor_value_info("image", TensorProto.FLOAT, ["batch", 3, DET_SIZE, DET_SIZE])],
        [helper.make_tensor_value_info("boxes", TensorProto.FLOAT, ["batch", 3, 4]),
         helper.make_tensor_value_info("scores", TensorProto.FLOAT, ["batch", 3, 3])],
        inits,
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    helper.set_model_props(model, {"model_name": "objdet", "model_version": "test", "input_size": str(DET_SIZE),
                                   "classes": json.dumps(CLASSES), **(extra or {})})
    onnx.checker.check_model(model, full_check=True)
    onnx.save(model, str(path))
    return path


@pytest.fixture(scope="module")
def object_models(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("object-models")
    write_standin_models(out)
    build_detector(out / "objdet.onnx")
    return out


@pytest.fixture(scope="module")
def osvc(object_models: Path) -> Iterator[Running]:
    with running(make_settings(object_models)) as run:
        yield run


@pytest.fixture(scope="module")
def http(osvc: Running) -> Iterator[httpx.Client]:
    with httpx.Client(base_url=osvc.url, timeout=30) as client:
        yield client


def _frame() -> np.ndarray:
    return np.full((FRAME, FRAME, 3), 255, np.uint8)


def _post(http: httpx.Client, **params) -> httpx.Response:
    return http.post("/grasps", params={"scale": SCALE, **params}, content=encode(_frame(), "PNG"),
                     headers={"Content-Type": "image/png"})


def test_engine_reads_the_detector(object_models):
    info = read_model_info(object_models / "objdet.onnx")
    assert info.kind == DETECTOR and info.detector.classes == tuple(CLASSES) and info.input_size == DET_SIZE


def test_objects_lists_the_classes(http):
    body = http.get("/objects").json()
    assert body["detector"] == "objdet" and body["classes"] == CLASSES
    assert body["rules"] == ["highest_score", "nearest_centroid"]
    assert body["conf_threshold"] == 0.25 and body["object_scale"] is None  # no metadata: defaults, letterbox


def test_grasps_only_on_the_requested_object(http):
    body = _post(http, object="pliers", top_k=3).json()
    assert body["found"] is True and body["object"] == "pliers"
    # two pliers, ranked by confidence, boxes in frame pixels (x2)
    assert [o["score"] for o in body["objects"]] == pytest.approx([0.9, 0.7], abs=1e-4)
    np.testing.assert_allclose(body["objects"][0]["box"], BOXES[0] * 2, atol=1e-3)
    assert body["grasps"], "the stand-in grasp net gives grasps everywhere"
    for g in body["grasps"]:
        assert g["object"]["class"] == "pliers"
        x0, y0, x1, y1 = shrink_box(np.array(g["object"]["box"]), 0.1)
        assert x0 <= g["center"][0] <= x1 and y0 <= g["center"][1] <= y1
    per_box: dict[float, list[float]] = {}
    for g in body["grasps"]:
        per_box.setdefault(g["object"]["score"], []).append(g["score"])
    assert all(len(v) <= 3 and v == sorted(v, reverse=True) for v in per_box.values())  # highest_score rule
    assert "detect_objects" in body["timing_ms"]


def test_same_answer_as_computed_here(http, object_models):
    from service_testlib import reference_grasps

    from grasp.objects import select_object_grasps

    ref = reference_grasps(object_models, "multi", _frame(), SCALE, top_k=100)
    rects = np.array([[*g["center"], g["width"], g["height"], g["angle"]] for g in ref])
    scores = np.array([g["score"] for g in ref])
    dets = ObjectBoxes(BOXES.astype(float) * 2, SCORES.max(1).astype(float), SCORES.argmax(1), tuple(CLASSES))
    want = select_object_grasps(dets, rects, scores, "hammer", "nearest_centroid").to_json()["grasps"][:5]
    got = _post(http, object="hammer", rule="nearest_centroid").json()["grasps"]
    assert len(got) == len(want)
    for g, w in zip(got, want, strict=True):
        np.testing.assert_allclose(g["center"], w["center"], atol=0.05)
        assert g["score"] == pytest.approx(w["score"], abs=1e-4)


def test_absent_object_is_found_false_not_an_error(http):
    r = _post(http, object="wrench")
    assert r.status_code == 200
    body = r.json()
    assert body["found"] is False and body["grasps"] == [] and body["objects"] == []
    assert "no wrench" in body["message"]


@pytest.mark.parametrize(("params", "words"), [
    ({"object": "banana"}, "unknown object 'banana'"),
    ({"object": "pliers", "rule": "random"}, "rule must be one of"),
    ({"rule": "highest_score"}, "object requests"),
    ({"object": "pliers", "model": "objdet"}, "object detector"),
])
def test_bad_object_requests_are_invalid_argument(http, params, words):
    r = _post(http, **params)
    assert r.status_code == 422, r.text  # the service's status for invalid_argument
    assert r.json()["error"]["code"] == "invalid_argument" and words in r.json()["error"]["message"]


def test_plain_requests_unchanged_and_metrics(http, osvc):
    assert "found" not in _post(http).json()
    before = osvc.metric("grasp_object_requests_total", object="pliers", found="true")
    _post(http, object="pliers")
    assert osvc.metric("grasp_object_requests_total", object="pliers", found="true") == before + 1
    assert osvc.metric("grasp_batch_size_count", model="objdet") >= 1  # the detector runs in the engine
    text = http.get("/metrics").text
    assert 'grasp_stage_duration_seconds_count{model="objdet",stage="inference"}' in text


def test_grpc_object_field(osvc):
    with grpc.insecure_channel(osvc.grpc_target) as channel:
        stub = grasp_pb2_grpc.GraspDetectorStub(channel)
        frame = grasp_pb2.Frame(frame_id=7, image=encode(_frame(), "PNG"), object="pliers", scale=SCALE)
        res = stub.Detect(frame, timeout=30)
        assert res.found and res.frame_id == 7
        assert [o.label for o in res.objects] == ["pliers", "pliers"]
        assert res.grasps
        absent = stub.Detect(grasp_pb2.Frame(image=frame.image, object="wrench", scale=SCALE), timeout=30)
        assert not absent.found and not absent.grasps
        with pytest.raises(grpc.RpcError) as e:
            stub.Detect(grasp_pb2.Frame(image=frame.image, object="banana", scale=SCALE), timeout=30)
        assert e.value.code() == grpc.StatusCode.INVALID_ARGUMENT


def test_grpc_rule_field_orders_like_http(osvc, http):
    with grpc.insecure_channel(osvc.grpc_target) as channel:
        stub = grasp_pb2_grpc.GraspDetectorStub(channel)
        image = encode(_frame(), "PNG")
        for rule in ("highest_score", "nearest_centroid"):
            res = stub.Detect(grasp_pb2.Frame(image=image, object="pliers", rule=rule, scale=SCALE), timeout=30)
            want = _post(http, object="pliers", rule=rule).json()
            assert res.found and res.rule == rule == want["rule"]
            got = [[g.center.x, g.center.y, g.score] for g in res.grasps]
            np.testing.assert_allclose(got, [[*g["center"], g["score"]] for g in want["grasps"]], atol=1e-3)
        default = stub.Detect(grasp_pb2.Frame(image=image, object="pliers", scale=SCALE), timeout=30)
        assert default.rule == "highest_score"  # the rule unset: the service's default, as over HTTP
        nearest = stub.Detect(grasp_pb2.Frame(image=image, object="pliers", rule="nearest_centroid", scale=SCALE),
                              timeout=30)
        def centres(r: grasp_pb2.GraspResult) -> list[tuple[float, float]]:
            return [(round(g.center.x, 2), round(g.center.y, 2)) for g in r.grasps]

        assert centres(nearest) != centres(default)  # the rule was applied


@pytest.mark.parametrize(("fields", "words"), [
    ({"object": "pliers", "rule": "random"}, "rule must be one of ['highest_score', 'nearest_centroid'], got 'random'"),
    ({"rule": "nearest_centroid"}, "applies to object requests"),
])
def test_grpc_bad_rule_is_invalid_argument(osvc, fields, words):
    with grpc.insecure_channel(osvc.grpc_target) as channel:
        stub = grasp_pb2_grpc.GraspDetectorStub(channel)
        with pytest.raises(grpc.RpcError) as e:
            stub.Detect(grasp_pb2.Frame(image=encode(_frame(), "PNG"), scale=SCALE, **fields), timeout=30)
        assert e.value.code() == grpc.StatusCode.INVALID_ARGUMENT and words in e.value.details()
        # on a stream the same frame gets a FrameError and the stream goes on
        frames = [grasp_pb2.Frame(frame_id=1, image=encode(_frame(), "PNG"), scale=SCALE, **fields),
                  grasp_pb2.Frame(frame_id=2, image=encode(_frame(), "PNG"), scale=SCALE, object="pliers")]
        results = list(stub.DetectStream(iter(frames), timeout=30))
        assert results[0].error.code == "invalid_argument" and words in results[0].error.message
        assert results[-1].frame_id == 2 and results[-1].found


def test_no_detector_loaded(tmp_path):
    write_standin_models(tmp_path)
    with running(make_settings(tmp_path)) as run, httpx.Client(base_url=run.url, timeout=30) as client:
        assert client.get("/objects").json()["classes"] == []
        r = client.post("/grasps", params={"object": "pliers"}, content=encode(_frame(), "PNG"),
                        headers={"Content-Type": "image/png"})
        assert r.status_code == 422 and "no object detector" in r.json()["error"]["message"]


def test_detector_threshold_and_physical_framing_from_its_metadata(tmp_path):
    # the detector says it sees objects at half the grasp net's scale and needs 0.75 confidence: a 256 px frame
    # sent at SCALE reaches it at SCALE / 2 (112 px of white in its 128 px input, 8 px grey around), so every
    # score is x 0.87: pliers 0.78 and 0.61, hammer 0.70 -> one pliers, and no hammer although the default
    # threshold (0.25) would find one
    write_standin_models(tmp_path)
    build_detector(tmp_path / "objdet.onnx", {"conf_threshold": "0.75", "object_scale": str(OBJECT_SCALE / 2)})
    level = (112**2 * 255 + (128**2 - 112**2) * 114) / 128**2 / 255
    with running(make_settings(tmp_path)) as run, httpx.Client(base_url=run.url, timeout=30) as client:
        listed = client.get("/objects").json()
        assert listed["conf_threshold"] == 0.75 and listed["object_scale"] == pytest.approx(OBJECT_SCALE / 2)
        body = _post(client, object="pliers").json()
        assert body["found"] is True and len(body["objects"]) == 1
        assert body["objects"][0]["score"] == pytest.approx(0.9 * level, abs=1e-3)
        np.testing.assert_allclose(body["objects"][0]["box"], (BOXES[0] - 8) / (SCALE / 2), atol=1e-3)
        hammer = _post(client, object="hammer").json()
        assert hammer["found"] is False and hammer["grasps"] == [] and "no hammer" in hammer["message"]


def test_each_requested_class_at_its_own_threshold_and_the_robot_stays_still(tmp_path, caplog):
    # global 0.75, hammer 0.65, pliers 0.80; a white 640 x 480 frame letterboxed into 128 px (96 px of white,
    # grey bands) scales every score by 0.862: hammer 0.69 -> found (its own 0.65, although below the global
    # 0.75), pliers 0.78 -> found false (its own 0.80, although above the global), and the robot asked for the
    # pliers refuses without moving
    import cv2

    from robot.cli import EXIT_REFUSED, main

    write_standin_models(tmp_path)
    build_detector(tmp_path / "objdet.onnx", {"conf_threshold": "0.75", "conf_thresholds": '{"hammer": 0.65, '
                                              '"pliers": 0.8}'})
    frame = np.full((480, 640, 3), 255, np.uint8)
    level = (128 * 96 * 255 + 128 * 32 * 114) / 128**2 / 255
    frames = tmp_path / "frames"
    frames.mkdir()
    cv2.imwrite(str(frames / "0.png"), frame)
    with running(make_settings(tmp_path)) as run, httpx.Client(base_url=run.url, timeout=30) as client:
        listed = client.get("/objects").json()
        assert listed["conf_threshold"] == 0.75
        assert listed["conf_thresholds"] == {"hammer": 0.65, "pliers": 0.8, "wrench": 0.75}

        def post(name: str) -> dict:
            return client.post("/grasps", params={"object": name}, content=encode(frame, "PNG"),
                               headers={"Content-Type": "image/png"}).json()

        hammer = post("hammer")
        assert hammer["found"] is True and [o["class"] for o in hammer["objects"]] == ["hammer"]
        score = hammer["objects"][0]["score"]
        assert score == pytest.approx(0.8 * level, abs=1e-3) and 0.65 <= score < 0.75
        pliers = post("pliers")
        assert 0.75 <= 0.9 * level < 0.8
        assert pliers["found"] is False and pliers["grasps"] == [] and "no pliers" in pliers["message"]
        code = main(["pick", "--config", str(ROBOT_CONFIGS / "sim_fixed_camera.yaml"), "--service",
                     run.grpc_target, "--source", str(frames), "--object", "pliers",
                     "--model", "multi"])  # the stand-ins have no multi-avg  # fmt: skip
    assert code == EXIT_REFUSED
    assert "no pliers on the table" in caplog.text and "nothing moved" in caplog.text
    assert "joint_command" not in caplog.text
