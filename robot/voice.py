"""Spoken commands: 16 kHz speech -> text in the commands' grammar -> :func:`robot.commands.parse_command`.

The recogniser is PocketSphinx (the ``voice`` extra), whose wheel carries its US-English acoustic model and
dictionary, constrained by a JSGF grammar generated from :mod:`robot.commands`' own vocabulary: [address]
[politeness] [request] [determiner] TOOL [tail].  A grammar decoder always answers inside its grammar, so what
it heard is checked against a free phone loop decoded on the same audio: the confidence is the lower of the
tool words' and the whole utterance's acoustic log-likelihood ratio per frame (nats; about 0 or above when the
grammar's phones are as good as the best free phones there, well below when it forced a command onto other
sounds).  Below :data:`MIN_CONFIDENCE` (chosen
on validation recordings, docs/ROBOT.md), no speech, or a hypothesis naming no known tool is not accepted:
nothing moves.  ``pocketsphinx`` and ``sounddevice`` are imported only when voice is used.
"""

from __future__ import annotations

import importlib
import logging
import math
import os
import shutil
import subprocess
import threading
import time
import wave
from collections.abc import Callable, Iterable, Iterator
from dataclasses import asdict, dataclass
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

from robot.commands import (
    ADDRESS,
    DETERMINERS,
    FILLER,
    POLITENESS,
    REQUESTS,
    TAILS,
    UnknownToolError,
    parse_command,
)

__all__ = [
    "MIN_CONFIDENCE",
    "SAMPLE_RATE",
    "VOICE_EXTRA",
    "Heard",
    "Recogniser",
    "VoiceError",
    "grammar",
    "listen",
    "read_wav",
    "say",
    "speech_until_silence",
]

LOG = logging.getLogger(__name__)
VOICE_EXTRA = "voice commands need the voice extra: pip install '.[voice]'"
SAMPLE_RATE = 16000  # what the acoustic model was trained on
PCM_BYTES = 2  # 16-bit signed samples
FRAME_S = 0.01  # PocketSphinx's feature frame
# The lowest confidence accepted (nats per frame, grammar against the phone loop): the lowest with no wrong
# motion on the validation recordings of loadtest/voice_corpus.py (results/voice/report.json), never the held-out
# ones.  Near misses score as high as the commands ("bring me the trench" heard as "... wrench" at 1.344), so it
# accepts few commands (docs/ROBOT.md "Spoken commands").
MIN_CONFIDENCE = 1.394
# The acoustic model's phones (CMU ARPAbet, as in its dictionary): the phone loop's words
PHONES = (
    *("AA", "AE", "AH", "AO", "AW", "AY", "B", "CH", "D", "DH", "EH", "ER", "EY", "F", "G", "HH", "IH", "IY", "JH"),
    *("K", "L", "M", "N", "NG", "OW", "OY", "P", "R", "S", "SH", "T", "TH", "UH", "UW", "V", "W", "Y", "Z", "ZH"),
)
# The phone loop's pruning: narrower than PocketSphinx's defaults (1e-48), ten times faster, the same phones
LOOP_BEAMS = {"beam": 1e-20, "pbeam": 1e-20, "wbeam": 1e-15}
LISTEN_MAX_S = 8.0  # the microphone is read at most this long for one command
REPLY_TIMEOUT_S = 10.0
NOT_WORDS = {"<s>", "</s>", "<sil>", "[NOISE]"}


class VoiceError(Exception):
    """Voice cannot be used as asked: the extra or a microphone is missing, or the audio is unreadable."""


def _pocketsphinx() -> ModuleType:
    try:
        return importlib.import_module("pocketsphinx")
    except ModuleNotFoundError:
        raise VoiceError(f"{VOICE_EXTRA} (no module 'pocketsphinx')") from None


def _alternatives(phrases: Iterable[str]) -> str:
    return " | ".join(dict.fromkeys(phrases))


def grammar(classes: Iterable[str], known: Callable[[str], bool] = lambda word: True) -> str:
    """A JSGF grammar of the commands naming ``classes`` by name (the typed commands' synonyms would widen
    the confusions); phrases with a word ``known`` rejects (not in the recogniser's dictionary) are left out."""

    def said(phrases: Iterable[str]) -> str:
        ok = [p for p in phrases if all(known(w) for w in p.split())]
        if not ok:
            raise VoiceError(f"no word of {list(phrases)} is in the recogniser's dictionary")
        return _alternatives(ok)

    rules = {
        "address": ADDRESS,
        "politeness": POLITENESS,
        "request": REQUESTS,
        "determiner": DETERMINERS,
        "tool": [c.replace("_", " ").lower() for c in classes],
        "tail": TAILS,
    }
    body = "\n".join(f"<{name}> = {said(phrases)};" for name, phrases in rules.items())
    return (
        "#JSGF V1.0;\ngrammar command;\n"
        "public <command> = [<address>] [<politeness>] [<request>] [<determiner>] <tool> [<tail>];\n"
        f"{body}\n"
    )


def resample(pcm: np.ndarray, rate: int, to: int = SAMPLE_RATE) -> np.ndarray:
    """Band-limited resampling (the spectrum cut or padded at the new Nyquist frequency), float samples."""
    if rate == to or len(pcm) == 0:
        return pcm.astype(np.float64)
    n_out = round(len(pcm) * to / rate)
    spectrum = np.fft.rfft(pcm.astype(np.float64))
    return np.fft.irfft(spectrum[: n_out // 2 + 1], n_out) * (n_out / len(pcm))


def read_wav(path: str | Path) -> np.ndarray:
    """A 16-bit PCM WAV as 16 kHz mono int16 samples (channels averaged, other rates resampled)."""
    try:
        with wave.open(str(path), "rb") as w:
            width, channels, rate = w.getsampwidth(), w.getnchannels(), w.getframerate()
            raw = w.readframes(w.getnframes())
    except (OSError, EOFError, wave.Error) as e:
        raise VoiceError(f"cannot read {path} as a WAV file: {e}") from None
    if width != PCM_BYTES:
        raise VoiceError(
            f"{path}: {8 * width}-bit samples; give 16-bit PCM (sox {path} -b 16 -c 1 -r {SAMPLE_RATE} out.wav)"
        )
    pcm = np.frombuffer(raw, "<i2").reshape(-1, channels).mean(axis=1)
    return np.clip(np.round(resample(pcm, rate)), -(2**15), 2**15 - 1).astype(np.int16)


@dataclass(frozen=True)
class Heard:
    """What the recogniser heard: the text, its confidence, the tool it names (None: rejected, ``reason``)."""

    text: str
    confidence: float
    tool: str | None
    reason: str
    speech_end_s: float  # where the last word ended in the audio
    decode_s: float  # the audio's end -> the parsed command

    @property
    def accepted(self) -> bool:
        return self.tool is not None

    def to_json(self) -> dict:
        """The run report's record of it."""
        out = asdict(self)
        out["confidence"] = round(self.confidence, 3) if math.isfinite(self.confidence) else None
        out["decode_s"] = round(self.decode_s, 4)
        out["accepted"] = self.accepted
        return out

    def reply(self) -> str:
        """What the robot says back."""
        if self.accepted:
            return f"Fetching the {self.tool}."
        return f"I heard {self.text!r}; {self.reason}. Please say it again." if self.text else "I heard nothing."


class Recogniser:
    """A PocketSphinx decoder on the grammar of ``classes``; :meth:`hear` applies the rejection rule."""

    def __init__(
        self,
        classes: Iterable[str],
        min_confidence: float = MIN_CONFIDENCE,
        synonyms: dict[str, tuple[str, ...]] | None = None,
    ) -> None:
        ps = _pocketsphinx()
        self.classes, self.synonyms, self.min_confidence = tuple(classes), synonyms, min_confidence
        self._decoder = ps.Decoder(samprate=SAMPLE_RATE, logfn=os.devnull)
        known = self._decoder.lookup_word
        self.grammar = grammar(self.classes, known=lambda w: known(w) is not None)
        self._decoder.add_jsgf_string("command", self.grammar)
        self._decoder.activate_search("command")
        self._loop = self._phone_loop(ps)

    @staticmethod
    def _phone_loop(ps: ModuleType) -> Any:  # noqa: ANN401 -- a pocketsphinx.Decoder
        """A decoder of any phone sequence: one state, each phone a word looping back to it."""
        loop = ps.Decoder(samprate=SAMPLE_RATE, logfn=os.devnull, **LOOP_BEAMS)
        names = [f"phone_{p.lower()}" for p in PHONES]
        for i, (name, phone) in enumerate(zip(names, PHONES, strict=True)):
            loop.add_word(name, phone, update=i == len(PHONES) - 1)
        each = 1.0 / len(names)
        arcs = [(0, 1, each, name) for name in names] + [(1, 0, 0.5), (1, 2, 0.5)]
        loop.add_fsg("loop", loop.create_fsg("loop", 0, 2, arcs))
        loop.activate_search("loop")
        return loop

    @staticmethod
    def _decode(d: Any, raw: bytes) -> list[tuple[str, int, int, float]]:  # noqa: ANN401
        """The best path: (word, first frame, last frame, acoustic log-likelihood in nats), silences left out.
        Each utterance starts from the initial noise estimate and cepstral mean: no answer hangs on earlier ones."""
        d.reinit_feat()
        d.set_cmn(d.config["cmninit"])
        d.start_utt()
        d.process_raw(raw, full_utt=True)
        d.end_utt()
        if d.hyp() is None:
            return []
        return [
            (s.word.split("(")[0], s.start_frame, s.end_frame, math.log(s.ascore) if s.ascore > 0 else -math.inf)
            for s in d.seg()
            if s.word not in NOT_WORDS and s.end_frame >= s.start_frame
        ]

    @staticmethod
    def _llr(words: list[tuple[str, int, int, float]], loop: list[tuple[str, int, int, float]]) -> float:
        """The words' log-likelihood against the loop's over the same frames, per frame (loop phones that
        straddle the span counted pro rata)."""
        frames = sum(e - s + 1 for _, s, e, _ in words)
        if not frames:
            return -math.inf
        own = sum(a for *_, a in words)
        other = 0.0
        for _, s, e, _ in words:
            for _, ps, pe, pa in loop:
                overlap = min(e, pe) - max(s, ps) + 1
                if overlap > 0:
                    other += pa * overlap / (pe - ps + 1)
        return (own - other) / frames

    def hear(self, pcm: np.ndarray) -> Heard:
        """Decode one utterance (16 kHz int16) and decide: a tool, or a reason for not moving."""
        t0 = time.perf_counter()
        raw = np.ascontiguousarray(pcm, "<i2").tobytes()
        words = self._decode(self._decoder, raw)
        text = " ".join(w for w, *_ in words)
        tool_words = [w for w in words if w[0] not in FILLER]
        if tool_words:
            loop = self._decode(self._loop, raw)
            confidence = min(self._llr(tool_words, loop), self._llr(words, loop))
        else:
            confidence = -math.inf
        end_s = (words[-1][2] + 1) * FRAME_S if words else 0.0
        tool, reason = None, ""
        if not words:
            reason = "no speech"
        elif not tool_words:
            reason = f"{text!r} names no tool"
        elif confidence < self.min_confidence:
            reason = f"confidence {confidence:.2f} below {self.min_confidence:.2f}"
        else:
            try:
                tool = parse_command(text, self.classes, self.synonyms).cls
                reason = "accepted"
            except UnknownToolError as e:
                reason = str(e)
        return Heard(text, confidence, tool, reason, end_s, time.perf_counter() - t0)


def speech_until_silence(frames: Iterable[bytes], rate: int = SAMPLE_RATE) -> tuple[bytes, float | None]:
    """The speech of a stream of PCM frames up to the first silence after it (PocketSphinx's endpointer,
    frames of its ``frame_bytes``) and the monotonic time that silence was detected (None: no speech)."""
    ep = _pocketsphinx().Endpointer(sample_rate=rate)
    speech: list[bytes] = []
    for frame in frames:
        if len(frame) < ep.frame_bytes:
            tail = ep.end_stream(frame)
            speech += [tail] if tail else []
            break
        was_in_speech = ep.in_speech
        got = ep.process(frame)
        if got:
            speech.append(got)
        if was_in_speech and not ep.in_speech:
            return b"".join(speech), time.monotonic()
    return b"".join(speech), (time.monotonic() if speech else None)


def _microphone_frames(frame_bytes: int, max_s: float) -> Iterator[bytes]:
    try:
        sd = importlib.import_module("sounddevice")
    except ModuleNotFoundError:
        raise VoiceError(f"--listen: {VOICE_EXTRA} (no module 'sounddevice')") from None
    except OSError as e:  # sounddevice without the PortAudio library
        raise VoiceError(f"--listen needs PortAudio (apt-get install libportaudio2): {e}") from None
    try:
        stream = sd.RawInputStream(samplerate=SAMPLE_RATE, channels=1, dtype="int16")
    except sd.PortAudioError as e:
        raise VoiceError(f"--listen: no microphone ({type(e).__name__}: {e}); give --say-wav FILE") from None
    n = frame_bytes // PCM_BYTES
    with stream:
        t_end = time.monotonic() + max_s
        while time.monotonic() < t_end:
            data, _ = stream.read(n)
            yield bytes(data)


def listen(max_s: float = LISTEN_MAX_S) -> tuple[np.ndarray, float | None]:
    """One spoken command from the default microphone: its 16 kHz samples and when its speech ended."""
    frame_bytes = _pocketsphinx().Endpointer(sample_rate=SAMPLE_RATE).frame_bytes
    LOG.info("listening (at most %.0f s)", max_s)
    speech, ended = speech_until_silence(_microphone_frames(frame_bytes, max_s))
    return np.frombuffer(speech, "<i2"), ended


def _speak(exe: str, text: str) -> None:
    try:
        done = subprocess.run([exe, text], capture_output=True, timeout=REPLY_TIMEOUT_S, check=False)
    except subprocess.TimeoutExpired:
        LOG.warning("espeak-ng took over %.0f s: reply cut", REPLY_TIMEOUT_S)
        return
    if done.returncode:
        LOG.warning("espeak-ng failed (%d): %s", done.returncode, done.stderr.decode(errors="replace").strip())


def say(text: str, wait: bool = False) -> threading.Thread | None:
    """Log ``text`` and speak it through espeak-ng when that is on PATH, in the background unless ``wait``
    (the arm need not wait for the reply); the speaking thread, None when there is no espeak-ng."""
    LOG.info("robot says: %s", text)
    exe = shutil.which("espeak-ng")
    if exe is None:
        return None
    speaker = threading.Thread(target=_speak, args=(exe, text), daemon=True)
    speaker.start()
    if wait:
        speaker.join()
    return speaker
