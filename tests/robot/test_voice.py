"""Spoken commands (robot.voice): real speech made here by espeak-ng, noise mixed in by sox, decoded by
PocketSphinx; in-grammar commands become their tool, out-of-grammar speech and silence move nothing."""

from __future__ import annotations

import json
import logging
import math
import sys
import wave

import numpy as np
import pytest
from robot_testlib import CONFIGS, FakeDetector, serve

from grasp_rpc.v1 import grasp_pb2
from loadtest.voice_audio import MISSING, Take, missing_tools, silence, speak
from robot import voice
from robot.cli import EXIT_CONFIG, EXIT_OK, EXIT_REFUSED, main
from robot.commands import REQUESTS, SYNONYMS

pytestmark = pytest.mark.skipif(bool(missing_tools()), reason=f"{MISSING}; missing: {missing_tools()}")

SIM_YAML = str(CONFIGS / "sim_fixed_camera.yaml")
TOOLS = tuple(SYNONYMS)
COMMANDS = [  # (take, tool): validation voices at the SNRs the targets name
    (Take("give me the hammer", "en-us+m3", 135, 10.0, "whitenoise", seed=8), "hammer"),
    (Take("could you pass me the spanner", "en-us", 150, 10.0, "pinknoise", seed=209), "spanner"),
    (Take("please hand me the wrench", "en-us", 150, 10.0, "pinknoise", seed=101), "wrench"),
    (Take("please hand me the pliers", "en-us+m3", 135, 20.0, "pinknoise", seed=151), "pliers"),
]
CONFIDENT = Take("bring me a screwdriver", "en-gb+f3", 170, 20.0, "pinknoise", seed=67)  # above MIN_CONFIDENCE
OUT_OF_GRAMMAR = [
    Take("what time is it", "en-us", 150, 20.0, seed=5),
    Take("give me the saw", "en-gb+f3", 170, 10.0, seed=6),
    Take("hello how are you", "en-us+m3", 135, None),
]


@pytest.fixture(scope="module")
def recogniser() -> voice.Recogniser:
    return voice.Recogniser(TOOLS)


@pytest.fixture(scope="module")
def permissive() -> voice.Recogniser:
    """Every tool the grammar heard, whatever its confidence: what the decoding alone gets right."""
    return voice.Recogniser(TOOLS, min_confidence=-math.inf)


class ObjectService(FakeDetector):
    """Whatever object is asked for lies in the middle of the frame, a grasp on it; records what was asked."""

    BOX = (220.0, 160.0, 420.0, 320.0)

    def __init__(self) -> None:
        super().__init__(grasps=lambda rgb: [(320.0, 240.0, 60.0, 20.0, 0.3, 0.9)])
        self.objects_asked: list[str] = []

    def _result(self, frame):
        self.objects_asked.append(frame.object)
        result = super()._result(frame)
        if frame.object:
            result.objects.append(grasp_pb2.DetectedObject(label=frame.object, score=0.9, box=list(self.BOX)))
        return result


@pytest.fixture
def object_service():
    servicer = ObjectService()
    server, port = serve(servicer)
    try:
        yield servicer, f"127.0.0.1:{port}"
    finally:
        server.stop(grace=None)


def test_the_grammar_is_the_commands_vocabulary():
    g = voice.grammar(("hammer", "claw_hammer", "zzyzx"), known=lambda w: w != "zzyzx")
    assert all(request in g for request in REQUESTS)
    tools = next(line for line in g.splitlines() if line.startswith("<tool>"))
    assert tools == "<tool> = hammer | claw hammer;"  # the unknown word is left out, no synonyms


def _tone(path, rate: int, channels: int = 1, width: int = 2, hz: float = 440.0, seconds: float = 0.5) -> None:
    t = np.arange(int(rate * seconds)) / rate
    pcm = (np.sin(2 * np.pi * hz * t) * 8000).astype("<i2")
    data = np.repeat(pcm[:, None], channels, axis=1)
    with wave.open(str(path), "wb") as w:
        w.setnchannels(channels)
        w.setsampwidth(width)
        w.setframerate(rate)
        w.writeframes(data.tobytes() if width == 2 else (data // 256 + 128).astype(np.uint8).tobytes())


def test_other_rates_and_channels_are_resampled_and_mixed_down(tmp_path):
    _tone(tmp_path / "t.wav", 22050, channels=2)
    pcm = voice.read_wav(tmp_path / "t.wav")
    assert pcm.dtype == np.int16 and len(pcm) == voice.SAMPLE_RATE // 2
    spectrum = np.abs(np.fft.rfft(pcm))
    assert np.argmax(spectrum) * voice.SAMPLE_RATE / len(pcm) == pytest.approx(440.0, abs=2.0)


def test_other_sample_widths_are_refused_clearly(tmp_path):
    _tone(tmp_path / "t8.wav", 16000, width=1)
    with pytest.raises(voice.VoiceError, match="8-bit samples; give 16-bit PCM"):
        voice.read_wav(tmp_path / "t8.wav")
    (tmp_path / "bad.wav").write_bytes(b"not a wav")
    with pytest.raises(voice.VoiceError, match="cannot read"):
        voice.read_wav(tmp_path / "bad.wav")


def test_without_the_extra_the_error_names_it(monkeypatch):
    monkeypatch.setitem(sys.modules, "pocketsphinx", None)
    with pytest.raises(voice.VoiceError, match=r"pip install '\.\[voice\]'"):
        voice.Recogniser(TOOLS)
    monkeypatch.setitem(sys.modules, "sounddevice", None)
    with pytest.raises(voice.VoiceError, match="voice extra"):
        list(voice._microphone_frames(960, 1.0))


@pytest.mark.parametrize(("take", "tool"), COMMANDS, ids=[f"{t.text} {t.snr_db:g} dB" for t, _ in COMMANDS])
def test_in_grammar_commands_in_noise_are_heard_as_their_tool(tmp_path, permissive, take, tool):
    heard = permissive.hear(voice.read_wav(speak(take, tmp_path / "c.wav")))
    assert heard.tool == tool and tool in heard.text, heard
    assert math.isfinite(heard.confidence) and heard.speech_end_s > 0


def test_a_confident_command_passes_the_threshold_and_a_lower_one_does_not(tmp_path, recogniser):
    heard = recogniser.hear(voice.read_wav(speak(CONFIDENT, tmp_path / "c.wav")))
    assert heard.accepted and heard.tool == "screwdriver" and heard.confidence >= voice.MIN_CONFIDENCE, heard
    take, tool = COMMANDS[0]
    low = recogniser.hear(voice.read_wav(speak(take, tmp_path / "l.wav")))
    assert not low.accepted and low.confidence < voice.MIN_CONFIDENCE and "below" in low.reason


@pytest.mark.parametrize("take", OUT_OF_GRAMMAR, ids=[t.text for t in OUT_OF_GRAMMAR])
def test_out_of_grammar_speech_names_no_tool(tmp_path, recogniser, take):
    heard = recogniser.hear(voice.read_wav(speak(take, tmp_path / "o.wav")))
    assert not heard.accepted and heard.reason != "accepted", heard


@pytest.mark.parametrize(("noise", "level"), [(None, 0.0), ("pinknoise", 0.01)])
def test_silence_is_no_speech(tmp_path, recogniser, noise, level):
    heard = recogniser.hear(voice.read_wav(silence(tmp_path / "s.wav", 1.5, noise, level)))
    assert not heard.accepted and heard.tool is None


def test_speech_ends_at_the_silence_after_it(tmp_path):
    path = speak(Take("give me the pliers"), tmp_path / "p.wav")
    pcm = np.concatenate([voice.read_wav(path), np.zeros(voice.SAMPLE_RATE * 2, np.int16)])
    raw = pcm.tobytes()
    chunks = [raw[i : i + 960] for i in range(0, len(raw), 960)]
    speech, ended = voice.speech_until_silence(iter(chunks))
    assert ended is not None and 0 < len(speech) < len(raw) - voice.SAMPLE_RATE * 2  # stopped before the end
    nothing, never = voice.speech_until_silence(iter([bytes(960)] * 50))
    assert nothing == b"" and never is None


def test_a_spoken_command_picks_its_tool_and_the_report_says_what_was_heard(tmp_path, object_service, frames):
    servicer, target = object_service
    wav = speak(CONFIDENT, tmp_path / "c.wav")
    report = tmp_path / "report.json"
    code = main(["pick", "--config", SIM_YAML, "--service", target, "--source", frames, "--backend", "dry-run",
                 "--say-wav", str(wav), "--report", str(report)])
    assert code == EXIT_OK and servicer.objects_asked == ["screwdriver"]
    out = json.loads(report.read_text())
    assert out["voice"]["tool"] == "screwdriver" and out["voice"]["accepted"] and "screwdriver" in out["voice"]["text"]
    assert out["voice"]["confidence"] >= voice.MIN_CONFIDENCE
    assert out["moved"] and 0 < out["speech_end_to_first_motion_s"] < 10


@pytest.mark.parametrize("what", ["out-of-grammar", "silence"])
def test_out_of_grammar_or_silence_moves_nothing(tmp_path, object_service, frames, caplog, what):
    servicer, target = object_service
    caplog.set_level(logging.INFO)
    path = tmp_path / "x.wav"
    wav = speak(OUT_OF_GRAMMAR[1], path) if what == "out-of-grammar" else silence(path, 1.0)
    report = tmp_path / "report.json"
    code = main(["pick", "--config", SIM_YAML, "--service", target, "--source", frames, "--backend", "dry-run",
                 "--say-wav", str(wav), "--report", str(report)])
    assert code == EXIT_REFUSED and servicer.objects_asked == []  # refused before the service was asked
    assert "joint_command" not in caplog.text and "nothing moved" in caplog.text
    assert "robot says: I heard" in caplog.text
    out = json.loads(report.read_text())
    assert out["moved"] is False and out["voice"]["tool"] is None and not out["voice"]["accepted"]


def test_listen_without_a_microphone_is_a_clear_error(caplog, monkeypatch):
    monkeypatch.setitem(sys.modules, "sounddevice", None)
    code = main(["pick", "--config", SIM_YAML, "--service", "127.0.0.1:1", "--listen"])
    assert code == EXIT_CONFIG and "--listen" in caplog.text and "nothing moved" in caplog.text
