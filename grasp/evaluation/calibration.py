"""Score calibration (numpy): the grasp score as the probability that the grasp lifts its object.

Platt scaling maps a score ``s`` in (0, 1) to ``sigmoid(scale * logit(s) + shift)``;
``scale`` and ``shift`` are fitted by logistic regression on executed trials
(score, lifted).  The multi-grasp net applies the same map inside its graph
(``MultiGraspConfig.score_scale`` / ``score_shift``), so every consumer of the
ONNX model sees calibrated scores and the ranking does not change (the map is
monotonic for ``scale > 0``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

ECE_BINS = 10  # equal-width score bins of the expected calibration error and the reliability diagram
EPS = 1e-6  # scores are clipped to [EPS, 1 - EPS] before the logit
NEWTON_STEPS = 100
RIDGE = 1e-3  # a weak prior on (scale, shift): keeps the fit finite when the trials are separable


def _sigmoid(x: np.ndarray) -> np.ndarray:
    return 0.5 * (1.0 + np.tanh(0.5 * x))  # no overflow for large |x|


def logit(p: np.ndarray) -> np.ndarray:
    p = np.clip(np.asarray(p, dtype=np.float64), EPS, 1 - EPS)
    return np.log(p / (1 - p))


@dataclass(frozen=True)
class Platt:
    """``p = sigmoid(scale * logit(score) + shift)``."""

    scale: float = 1.0
    shift: float = 0.0

    def __call__(self, scores: np.ndarray) -> np.ndarray:
        return _sigmoid(self.scale * logit(scores) + self.shift)

    def compose(self, inner_scale: float, inner_shift: float) -> Platt:
        """This map applied after ``sigmoid(inner_scale * z + inner_shift)``, as one map of the logit ``z``."""
        return Platt(self.scale * inner_scale, self.scale * inner_shift + self.shift)


def fit_platt(scores: np.ndarray, lifted: np.ndarray) -> Platt:
    """Platt scaling of scores (N,) against outcomes (N,) bool: Newton's method on the log-likelihood
    with Platt's smoothed targets ((N+ + 1) / (N+ + 2) and 1 / (N- + 2)), so few trials do not overfit."""
    z = logit(scores)
    lifted = np.asarray(lifted, dtype=bool)
    if z.size != lifted.size or z.size < 2:
        raise ValueError(f"need at least 2 trials with one outcome each, got {z.size} scores, {lifted.size} outcomes")
    n_pos, n_neg = int(lifted.sum()), int((~lifted).sum())
    y = np.where(lifted, (n_pos + 1) / (n_pos + 2), 1 / (n_neg + 2))
    x = np.column_stack([z, np.ones_like(z)])

    def loss(w: np.ndarray) -> float:
        u = x @ w  # cross-entropy with logits, written without overflow
        return float(np.sum(np.logaddexp(0.0, u) - y * u) + 0.5 * RIDGE * w @ w)

    w = np.array([1.0, 0.0])
    for _ in range(NEWTON_STEPS):
        p = _sigmoid(x @ w)
        grad = x.T @ (p - y) + RIDGE * w
        hess = (x * (p * (1 - p))[:, None]).T @ x + RIDGE * np.eye(2)
        step = np.linalg.solve(hess, grad)
        t, before = 1.0, loss(w)
        while loss(w - t * step) > before and t > 1e-8:  # backtracking: Newton may overshoot on a flat side
            t *= 0.5
        w = w - t * step
        if np.abs(t * step).max() < 1e-10:
            break
    return Platt(float(w[0]), float(w[1]))


def reliability(probs: np.ndarray, lifted: np.ndarray, bins: int = ECE_BINS) -> list[dict]:
    """Per equal-width bin of ``probs`` (N,): its range, trial count, mean predicted and observed lift rate."""
    p = np.asarray(probs, dtype=np.float64)
    y = np.asarray(lifted, dtype=np.float64)
    idx = np.minimum((p * bins).astype(np.int64), bins - 1)
    rows = []
    for b in range(bins):
        m = idx == b
        rows.append({"lo": b / bins, "hi": (b + 1) / bins, "count": int(m.sum()),
                     "mean_score": float(p[m].mean()) if m.any() else None,
                     "lift_rate": float(y[m].mean()) if m.any() else None})
    return rows


def expected_calibration_error(probs: np.ndarray, lifted: np.ndarray, bins: int = ECE_BINS) -> float:
    """Trial-weighted mean |mean score - lift rate| over equal-width score bins."""
    rows = reliability(probs, lifted, bins)
    n = sum(r["count"] for r in rows)
    if not n:
        raise ValueError("no trials")
    return float(sum(r["count"] * abs(r["mean_score"] - r["lift_rate"]) for r in rows if r["count"]) / n)


def ece_sampling_floor(probs: np.ndarray, n: int, draws: int = 2000, seed: int = 0) -> np.ndarray:
    """ECEs (draws,) of ``n`` trials drawn with replacement from ``probs`` (N,) with outcomes ~ Bernoulli(prob):
    what a perfectly calibrated score shows on ``n`` trials from sampling noise alone (the ECE is biased upwards)."""
    p = np.asarray(probs, dtype=np.float64)
    if p.size == 0 or n < 1:
        raise ValueError(f"need scores and n >= 1, got {p.size} scores and n={n}")
    rng = np.random.default_rng(seed)
    out = np.empty(draws)
    for i in range(draws):
        q = rng.choice(p, size=n)
        out[i] = expected_calibration_error(q, rng.random(n) < q)
    return out


def reliability_diagram(probs: np.ndarray, lifted: np.ndarray, path: str | Path, title: str,
                        bins: int = ECE_BINS) -> None:
    """PNG: observed lift rate against the score per bin (bars), the diagonal, and the trial counts."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = reliability(probs, lifted, bins)
    ece = expected_calibration_error(probs, lifted, bins)
    fig, (a, b) = plt.subplots(2, 1, figsize=(5, 6), height_ratios=[3, 1], sharex=True)
    centres = [(r["lo"] + r["hi"]) / 2 for r in rows]
    a.bar(centres, [r["lift_rate"] or 0 for r in rows], width=1 / bins, edgecolor="k", alpha=0.7,
          label="observed lift rate")
    a.plot([0, 1], [0, 1], "k--", label="perfect calibration")
    a.plot([r["mean_score"] for r in rows if r["count"]], [r["lift_rate"] for r in rows if r["count"]],
           "o-", color="C3", label="mean score in bin")
    a.set_ylabel("fraction of grasps that lifted")
    a.set_xlim(0, 1)
    a.set_ylim(0, 1)
    a.set_title(f"{title}\nECE {ece:.3f} over {len(np.asarray(probs))} trials")
    a.legend(loc="upper left", fontsize=8)
    b.bar(centres, [r["count"] for r in rows], width=1 / bins, edgecolor="k", color="C0")
    b.set_xlabel("grasp score")
    b.set_ylabel("trials")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
