"""grasp.evaluation.calibration: Platt fit, ECE, reliability diagram."""

from __future__ import annotations

import numpy as np
import pytest

from grasp.evaluation.calibration import (
    Platt,
    ece_sampling_floor,
    expected_calibration_error,
    fit_platt,
    logit,
    reliability,
    reliability_diagram,
)


def synthetic(scale: float, shift: float, n: int = 20000, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Scores whose true lift probability is sigmoid(scale * logit(score) + shift)."""
    rng = np.random.default_rng(seed)
    z = rng.normal(1.0, 2.0, n)
    truth = 1 / (1 + np.exp(-(scale * z + shift)))
    return 1 / (1 + np.exp(-z)), rng.random(n) < truth


def test_fit_recovers_the_true_map():
    scores, lifted = synthetic(0.5, -1.0)
    p = fit_platt(scores, lifted)
    assert p.scale == pytest.approx(0.5, abs=0.05)
    assert p.shift == pytest.approx(-1.0, abs=0.08)


def test_calibrating_removes_the_error():
    scores, lifted = synthetic(0.4, -0.8)
    before = expected_calibration_error(scores, lifted)
    after = expected_calibration_error(fit_platt(scores, lifted)(scores), lifted)
    assert before > 0.1
    assert after < 0.02


def test_fit_stays_finite_when_trials_are_separable():
    scores = np.array([0.2, 0.3, 0.4, 0.8, 0.9, 0.95])
    p = fit_platt(scores, scores > 0.5)
    assert np.isfinite([p.scale, p.shift]).all() and p.scale > 0
    assert p(np.array([0.9]))[0] > p(np.array([0.3]))[0]


def test_fit_needs_matching_trials():
    with pytest.raises(ValueError, match="at least 2"):
        fit_platt(np.array([0.5]), np.array([True]))
    with pytest.raises(ValueError):
        fit_platt(np.array([0.5, 0.6]), np.array([True]))


def test_identity_and_composition():
    s = np.array([0.1, 0.5, 0.9])
    np.testing.assert_allclose(Platt()(s), s, atol=1e-9)
    inner, outer = Platt(2.0, -0.5), Platt(0.7, 0.3)
    z = logit(s)
    raw = 1 / (1 + np.exp(-z))
    np.testing.assert_allclose(outer.compose(2.0, -0.5)(raw), outer(inner(raw)), atol=1e-9)


def test_ece_by_hand():
    # bin [0.9, 1.0): 4 trials scored 0.95, 2 lifted -> |0.95 - 0.5| = 0.45; bin [0.1, 0.2): 1 trial 0.1, lifted -> 0.9
    probs = np.array([0.95, 0.95, 0.95, 0.95, 0.1])
    lifted = np.array([True, False, True, False, True])
    assert expected_calibration_error(probs, lifted) == pytest.approx((4 * 0.45 + 0.9) / 5)
    rows = reliability(probs, lifted)
    assert [r["count"] for r in rows] == [0, 1, 0, 0, 0, 0, 0, 0, 0, 4]
    assert rows[9]["lift_rate"] == 0.5 and rows[0]["mean_score"] is None


def test_reliability_diagram_is_a_png(tmp_path):
    scores, lifted = synthetic(1.0, 0.0, n=500)
    path = tmp_path / "rel.png"
    reliability_diagram(scores, lifted, path, "test")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and path.stat().st_size > 5000


def test_the_sampling_floor_is_what_a_perfect_score_shows_on_few_trials():
    scores, _ = synthetic(1.0, 0.0, n=5000)
    small, large = ece_sampling_floor(scores, 100, draws=300), ece_sampling_floor(scores, 5000, draws=50)
    assert small.mean() > 2 * large.mean() > 0 and large.mean() < 0.02
    rng = np.random.default_rng(1)  # one perfectly calibrated sample of 100 lies inside the floor's spread
    q = rng.choice(scores, 100)
    assert np.percentile(small, 1) < expected_calibration_error(q, rng.random(100) < q) < np.percentile(small, 99)
    assert np.array_equal(ece_sampling_floor(scores, 50, draws=20, seed=3), ece_sampling_floor(scores, 50, 20, 3))
    with pytest.raises(ValueError, match="n >= 1"):
        ece_sampling_floor(scores, 0)
