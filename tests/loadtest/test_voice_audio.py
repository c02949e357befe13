"""The voice recordings (loadtest.voice_audio): espeak-ng speech at 16 kHz, sox noise at the asked SNR."""

from __future__ import annotations

import numpy as np
import pytest

from loadtest.voice_audio import MISSING, Take, missing_tools, rms, silence, speak, speech_rms
from robot.voice import SAMPLE_RATE, read_wav

pytestmark = pytest.mark.skipif(bool(missing_tools()), reason=f"{MISSING}; missing: {missing_tools()}")


@pytest.mark.parametrize(("snr_db", "noise"), [(20.0, "whitenoise"), (10.0, "pinknoise")])
def test_noise_is_mixed_in_at_the_snr(tmp_path, snr_db, noise):
    clean = read_wav(speak(Take("give me the pliers"), tmp_path / "c.wav")).astype(np.float64)
    noisy = read_wav(speak(Take("give me the pliers", snr_db=snr_db, noise=noise, seed=3), tmp_path / "n.wav"))
    assert len(noisy) == len(clean) > SAMPLE_RATE // 2
    added = (noisy - clean).astype(np.int16)
    measured = 20 * np.log10(speech_rms(clean.astype(np.int16)) / rms(added))
    assert measured == pytest.approx(snr_db, abs=0.2)


def test_seeds_cut_different_noise(tmp_path):
    a = read_wav(speak(Take("stop", snr_db=10.0, seed=1), tmp_path / "a.wav"))
    b = read_wav(speak(Take("stop", snr_db=10.0, seed=2), tmp_path / "b.wav"))
    assert len(a) == len(b) and not np.array_equal(a, b)


def test_silence_has_the_asked_level(tmp_path):
    assert rms(read_wav(silence(tmp_path / "d.wav", 1.0))) == 0.0
    level = rms(read_wav(silence(tmp_path / "n.wav", 1.0, "brownnoise", 0.02, seed=4)))
    assert level == pytest.approx(0.02, rel=0.02)
