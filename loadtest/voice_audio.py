"""Spoken-command recordings made on this machine: espeak-ng speaks, sox converts to 16 kHz mono and mixes in
noise at a signal-to-noise ratio.  Used by the voice corpus (:mod:`loadtest.voice_corpus`) and the voice tests.
"""

from __future__ import annotations

import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from robot.voice import SAMPLE_RATE, read_wav

__all__ = ["MISSING", "Take", "missing_tools", "rms", "silence", "speak", "speech_rms"]

PAD_S = 0.3  # silence before and after the words, as a microphone's recording would have
NOISE_S = 60.0  # the long noise each clip's noise is cut from, at an offset the seed chooses
FRAME = SAMPLE_RATE // 50  # 20 ms
ACTIVE_DB = -40.0  # frames this far below the loudest one are the pauses, not the speech
MISSING = "voice recordings need espeak-ng and sox (apt-get install espeak-ng sox)"


@dataclass(frozen=True)
class Take:
    """One recording: what is said (or "" for none), by which voice at which speed, the noise at an SNR."""

    text: str
    voice: str = "en-us"
    speed: int = 150  # words per minute
    snr_db: float | None = None  # None: clean
    noise: str = "whitenoise"  # a sox synth type: whitenoise, pinknoise, brownnoise
    seed: int = 0


def missing_tools() -> list[str]:
    """The programs these recordings need that are not on PATH."""
    return [t for t in ("espeak-ng", "sox") if shutil.which(t) is None]


def _run(*cmd: str) -> None:
    subprocess.run(cmd, check=True, capture_output=True)


def rms(pcm: np.ndarray) -> float:
    """Root mean square of int16 samples, in full-scale units (1.0: a full-scale square wave)."""
    return float(np.sqrt(np.mean((pcm.astype(np.float64) / 2**15) ** 2))) if len(pcm) else 0.0


def speech_rms(pcm: np.ndarray) -> float:
    """The level of the sounding part: RMS over the 20 ms frames within :data:`ACTIVE_DB` of the loudest."""
    n = FRAME * (len(pcm) // FRAME)
    frames = pcm[:n].astype(np.float64).reshape(-1, FRAME) / 2**15
    level = np.sqrt(np.mean(frames**2, axis=1))
    active = frames[level >= level.max() * 10 ** (ACTIVE_DB / 20)] if n else frames
    return float(np.sqrt(np.mean(active**2))) if active.size else 0.0


def _noise(path: Path, take: Take, seconds: float, work: Path) -> None:
    """``seconds`` of the take's noise colour cut from a repeatable long noise at a seeded offset."""
    long = work / f"{take.noise}.wav"
    if not long.exists():
        _run("sox", "-R", "-n", "-r", str(SAMPLE_RATE), "-c", "1", "-b", "16", str(long),
             "synth", str(NOISE_S), take.noise, "vol", "0.5")
    start = np.random.default_rng(take.seed).uniform(0, NOISE_S - seconds - 1)
    _run("sox", str(long), str(path), "trim", f"{start:.3f}", f"{seconds:.3f}")


def speak(take: Take, path: Path) -> Path:
    """Write ``take`` as a 16 kHz mono 16-bit WAV at ``path`` (noise mixed in by sox at ``snr_db``)."""
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        raw, clean = work / "raw.wav", work / "clean.wav"
        _run("espeak-ng", "-v", take.voice, "-s", str(take.speed), "-w", str(raw), take.text)
        _run("sox", str(raw), "-r", str(SAMPLE_RATE), "-c", "1", "-b", "16", str(clean),
             "pad", str(PAD_S), str(PAD_S))
        if take.snr_db is None:
            shutil.copyfile(clean, path)
            return path
        speech = read_wav(clean)
        noise = work / "noise.wav"
        _noise(noise, take, len(speech) / SAMPLE_RATE, work)
        gain = speech_rms(speech) / (rms(read_wav(noise)) * 10 ** (take.snr_db / 20))
        _run("sox", "-m", "-v", "1", str(clean), "-v", f"{gain:.6f}", str(noise), "-b", "16", str(path))
    return path


def silence(path: Path, seconds: float, noise: str | None = None, level: float = 0.0, seed: int = 0) -> Path:
    """A recording with no speech: digital silence, or ``noise`` (a sox synth type) scaled to ``level``."""
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        if noise is None:
            _run("sox", "-D", "-n", "-r", str(SAMPLE_RATE), "-c", "1", "-b", "16", str(path), "trim", "0", str(seconds))
            return path
        cut = work / "cut.wav"
        _noise(cut, Take("", noise=noise, seed=seed), seconds, work)
        _run("sox", "-v", f"{level / max(rms(read_wav(cut)), 1e-9):.6f}", str(cut), str(path))
    return path
