"""What every simulated run shares: the service called and timed per trial, and the summary's common tail."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from robot.detections import GraspCandidates
from robot.sources import CapturedFrame

__all__ = ["RunConfig", "TimedService", "count_outcomes", "run_summary", "LIFT_SUCCESS_FRACTION"]

LIFT_SUCCESS_FRACTION = 0.5  # lifted / held = raised by at least half the lift height
MS_PER_S = 1000.0


@dataclass(frozen=True, kw_only=True)
class RunConfig:
    """What every simulated run is given: ``trials``, the ``seed`` of its draws, depth images or the table plane."""

    trials: int = 20
    seed: int = 0
    use_depth: bool = True


class TimedService:
    """``detect(CapturedFrame) -> GraspCandidates`` (the service), timing every answered request and
    remembering the model that answered; :class:`robot.streaming.ServiceUnavailable` passes through."""

    def __init__(self, detect: Callable[[CapturedFrame], GraspCandidates]) -> None:
        self.detect = detect
        self.service_ms: list[float] = []
        self.model: tuple[str, str] = ("", "")

    def __call__(self, frame: CapturedFrame) -> GraspCandidates:
        ts = time.monotonic()
        det = self.detect(frame)
        self.service_ms.append((time.monotonic() - ts) * MS_PER_S)
        self.model = (det.model, det.model_version)
        return det


def count_outcomes(records: list[dict]) -> dict[str, int]:
    """Trials per ``outcome``, in the order outcomes first occur."""
    outcomes: dict[str, int] = {}
    for r in records:
        outcomes[r["outcome"]] = outcomes.get(r["outcome"], 0) + 1
    return outcomes


def run_summary(records: list[dict], service: TimedService, depth: bool, seed: int) -> dict:
    """The end of every run's JSON summary: model, settings, mean timings and the per-trial records."""
    ms = service.service_ms
    return {
        "model": service.model[0],
        "model_version": service.model[1],
        "depth": depth,
        "seed": seed,
        "service_ms_mean": round(float(np.mean(ms)), 1) if ms else None,
        "trial_s_mean": round(float(np.mean([r["seconds"] for r in records])), 2) if records else None,
        "records": records,
    }
