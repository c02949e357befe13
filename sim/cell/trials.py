"""What every simulated run shares: the service called and timed per trial, and the summary's common tail."""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from robot.backends.base import BaxterBackend
from robot.calibration import Calibration
from robot.detections import GraspCandidates
from robot.pipeline import FITTED, STOPS_BEFORE_MOTION, TURNED, PickAttempt, pick_until_held
from robot.selection import SelectionRule
from robot.sources import CapturedFrame, FrameSource
from robot.streaming import ServiceUnavailable

__all__ = [
    "RunConfig",
    "TimedService",
    "count_outcomes",
    "run_summary",
    "retry_looks",
    "picks_until_held",
    "grasp_record",
    "LIFT_SUCCESS_FRACTION",
]

LOG = logging.getLogger(__name__)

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


def grasp_record(attempt: PickAttempt) -> dict:
    """The chosen grasp as an attempt's record shows it: its score, the pose's opening, ``refit`` where the
    pipeline refitted it (:data:`robot.pipeline.TURNED` or :data:`robot.pipeline.FITTED`)."""
    out: dict = {}
    if attempt.selected is not None:
        out["score"] = round(attempt.selected.score, 4)
        if attempt.selected.reason in (TURNED, FITTED):
            out["refit"] = attempt.selected.reason
    if attempt.pose is not None:
        out["opening_m"] = round(attempt.pose.opening, 4)
    return out


def retry_looks(
    det: GraspCandidates, frame: CapturedFrame, source: FrameSource, service: TimedService
) -> Callable[[], tuple[GraspCandidates, CapturedFrame] | None]:
    """``look()`` for :func:`robot.pipeline.pick_until_held`: the trial's first answer, then per retry a fresh
    frame and the service's answer to it (``None``, no retry, when the service does not answer)."""
    first: list[tuple[GraspCandidates, CapturedFrame]] = [(det, frame)]

    def look() -> tuple[GraspCandidates, CapturedFrame] | None:
        if first:
            return first.pop()
        fresh = source.read()
        try:
            return service(fresh), fresh
        except ServiceUnavailable as e:
            LOG.warning("no retry: %s", e)
            return None

    return look


def picks_until_held(
    robot: BaxterBackend,
    look: Callable[[], tuple[GraspCandidates, CapturedFrame] | None],
    calib: Calibration,
    rule: SelectionRule,
    use_depth: bool,
    outcome: Callable[[PickAttempt], dict],
    on_step: Callable[[str], None] | None = None,
) -> dict:
    """One trial's picks (:func:`robot.pipeline.pick_until_held`) and its record. ``outcome(attempt)`` makes each
    attempt's record before the next attempt moves anything; the trial's is the last attempt's, or, when the last
    one stopped before any motion, the last one that moved the arm. ``first_outcome`` is the first attempt's, and
    ``attempts`` lists every record when there was more than one."""
    tries: list[dict] = []
    attempts = pick_until_held(
        robot, look, calib, rule, use_depth, on_step=on_step, on_attempt=lambda a: tries.append(outcome(a))
    )
    final = next(
        (t for a, t in zip(reversed(attempts), reversed(tries), strict=True) if a.stage not in STOPS_BEFORE_MOTION),
        tries[-1],
    )
    rec = {**final, "first_outcome": tries[0]["outcome"]}
    if len(tries) > 1:
        rec["attempts"] = tries
    return rec


def count_outcomes(records: list[dict]) -> dict[str, int]:
    """Trials per ``outcome``, in the order outcomes first occur."""
    outcomes: dict[str, int] = {}
    for r in records:
        outcomes[r["outcome"]] = outcomes.get(r["outcome"], 0) + 1
    return outcomes


def run_summary(records: list[dict], service: TimedService, cfg: RunConfig, calib: Calibration) -> dict:
    """The end of every run's JSON summary: model, settings (``attempts``: the picks a trial may make;
    ``finger_gap_m`` / ``tip_clearance_m``: the gap the fingers close to, the fingertips' height above the table),
    mean timings and the per-trial records."""
    ms = service.service_ms
    return {
        "model": service.model[0],
        "model_version": service.model[1],
        "depth": cfg.use_depth,
        "seed": cfg.seed,
        "attempts": calib.pick.attempts,
        "finger_gap_m": calib.gripper.min_opening,
        "tip_clearance_m": calib.gripper.table_clearance,
        "attempts_mean": round(float(np.mean([len(r.get("attempts", [r])) for r in records])), 3) if records else None,
        "service_ms_mean": round(float(np.mean(ms)), 1) if ms else None,
        "trial_s_mean": round(float(np.mean([r["seconds"] for r in records])), 2) if records else None,
        "records": records,
    }
