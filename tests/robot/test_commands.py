"""Text commands (robot.commands): tool names, synonyms, plurals, unknown words."""

from __future__ import annotations

import json

import numpy as np
import pytest
from robot_testlib import CONFIGS, FakeDetector, serve

from grasp_rpc.v1 import grasp_pb2
from robot.cli import EXIT_CONFIG, EXIT_OK, EXIT_REFUSED, main
from robot.commands import ParsedCommand, UnknownToolError, parse_command

SIM_YAML = str(CONFIGS / "sim_fixed_camera.yaml")

CLASSES = ("hammer", "screwdriver", "wrench", "pliers", "spanner", "file")


@pytest.mark.parametrize(
    ("text", "cls"),
    [
        ("give me the pliers", "pliers"),
        ("Hand me a Phillips, please!", "screwdriver"),
        ("I need the adjustable spanner", "wrench"),  # the longer phrase wins over "spanner"
        ("pick up the hammers", "hammer"),
        ("get a combination wrench", "spanner"),
        ("the monkey wrench", "wrench"),
        ("FILES please", "file"),
        ("spanner", "spanner"),
    ],
)
def test_commands_map_to_classes(text, cls):
    parsed = parse_command(text, CLASSES)
    assert isinstance(parsed, ParsedCommand) and parsed.cls == cls and parsed.text == text


def test_unknown_word_names_it_and_the_known_tools():
    with pytest.raises(UnknownToolError) as e:
        parse_command("bring me the banana", CLASSES)
    assert e.value.asked == "banana"
    assert "banana" in str(e.value) and "hammer, screwdriver" in str(e.value)


def test_no_tool_named():
    with pytest.raises(UnknownToolError, match="names no tool"):
        parse_command("give me", CLASSES)


def test_only_classes_the_detector_knows():
    with pytest.raises(UnknownToolError, match="I can fetch: hammer"):
        parse_command("give me the pliers", ("hammer",))
    assert parse_command("a drill please", ("drill",)).cls == "drill"  # a user's detector class


# --- robot pick --object / --say against a fake service that knows a pliers in the middle of the frame ---


class ToolService(FakeDetector):
    """Grasps everywhere; with ``object`` set: only the pliers exists (grasps inside its box), else not found."""

    BOX = (220.0, 160.0, 420.0, 320.0)

    def __init__(self) -> None:
        super().__init__(grasps=lambda rgb: [(320.0, 240.0, 60.0, 20.0, 0.3, 0.9), (40.0, 40.0, 60.0, 20.0, 0.0, 0.95)])
        self.objects_asked: list[str] = []
        self.rules_asked: list[str] = []

    def _result(self, frame):
        result = super()._result(frame)
        self.objects_asked.append(frame.object)
        self.rules_asked.append(frame.rule)
        if not frame.object:
            return result
        if frame.object != "pliers":
            del result.grasps[:]
            result.found = False
            return result
        keep = [g for g in result.grasps if self.BOX[0] <= g.center.x <= self.BOX[2]]
        del result.grasps[:]
        result.grasps.extend(keep)
        result.objects.append(grasp_pb2.DetectedObject(label="pliers", score=0.9, box=list(self.BOX)))
        return result


@pytest.fixture
def tool_service():
    servicer = ToolService()
    server, port = serve(servicer)
    yield servicer, f"127.0.0.1:{port}"
    server.stop(grace=None)


def test_pick_said_tool_moves_to_its_grasp(tool_service, frames, capsys):
    servicer, target = tool_service
    code = main(["pick", "--config", SIM_YAML, "--service", target, "--source", frames, "--say", "give me the pliers"])
    assert code == EXIT_OK
    assert servicer.objects_asked == ["pliers"]
    out = json.loads(capsys.readouterr().out)
    assert out["moved"] and out["pick"]["ok"]


def test_absent_tool_warns_and_does_not_move(tool_service, frames, capsys, caplog):
    servicer, target = tool_service
    code = main(["pick", "--config", SIM_YAML, "--service", target, "--source", frames, "--object", "hammer"])
    assert code == EXIT_REFUSED
    assert "no hammer on the table" in caplog.text and "nothing moved" in caplog.text
    assert capsys.readouterr().out == ""  # no pick report: nothing moved


def test_unknown_word_is_refused_before_anything(caplog):
    code = main(["pick", "--config", SIM_YAML, "--service", "127.0.0.1:1", "--say", "bring me the banana"])
    assert code == EXIT_REFUSED
    assert "I don't know 'banana'" in caplog.text and "I can fetch: hammer" in caplog.text


def test_rule_is_sent_with_the_object_request(tool_service, frames, capsys):
    servicer, target = tool_service
    args = ["pick", "--config", SIM_YAML, "--service", target, "--source", frames, "--object", "pliers"]
    assert main([*args, "--rule", "nearest_centroid"]) == EXIT_OK
    assert main(args) == EXIT_OK
    assert servicer.rules_asked == ["nearest_centroid", ""]  # unset: the service's default
    assert json.loads(capsys.readouterr().out.splitlines()[0])["moved"]


def test_rule_from_the_environment(tool_service, frames, monkeypatch):
    servicer, target = tool_service
    monkeypatch.setenv("ROBOT_RULE", "nearest_centroid")
    assert main(["pick", "--config", SIM_YAML, "--service", target, "--source", frames, "--say", "the pliers"]) == 0
    assert servicer.rules_asked == ["nearest_centroid"]


def test_rule_without_an_object_is_refused_before_anything(tool_service, frames, caplog):
    servicer, target = tool_service
    code = main(["pick", "--config", SIM_YAML, "--service", target, "--source", frames, "--rule", "highest_score"])
    assert code == EXIT_CONFIG and "applies to object requests" in caplog.text
    assert servicer.objects_asked == []  # nothing was asked, nothing moved


def test_stream_settings_carry_the_rule():
    from robot.sources import CapturedFrame
    from robot.streaming import StreamSettings, _request

    frame = CapturedFrame(np.zeros((8, 8, 3), np.uint8), stamp_ns=2, frame_id=1)
    req = _request(frame, StreamSettings(object="pliers", rule="nearest_centroid"))
    assert (req.object, req.rule) == ("pliers", "nearest_centroid")
