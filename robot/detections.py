"""Service results as plain arrays: ``grasp_rpc.v1.GraspResult`` -> :class:`GraspCandidates`.

One frame's ranked grasp candidates (and the objects the service detected, :class:`DetectedObject`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

__all__ = ["DetectedObject", "GraspCandidates", "from_result"]

NS_PER_S = 1e9


@dataclass(frozen=True)
class DetectedObject:
    """An object box ``(x0, y0, x1, y1)`` in frame pixels from a detector."""

    label: str
    score: float
    box: tuple[float, float, float, float]

    @property
    def centroid(self) -> tuple[float, float]:
        x0, y0, x1, y1 = self.box
        return (x0 + x1) / 2, (y0 + y1) / 2


@dataclass(frozen=True)
class GraspCandidates:
    """Ranked grasps of one frame: ``rects (ndarray[N, 5])`` frame pixels, ``scores (ndarray[N])``."""

    frame_id: int
    capture_time_ns: int
    rects: np.ndarray
    scores: np.ndarray
    width: int = 0
    height: int = 0
    model: str = ""
    model_version: str = ""
    objects: tuple[DetectedObject, ...] = ()
    found: bool = True
    received_ns: int = field(default_factory=time.time_ns)
    dropped_before: int = 0
    error: str = ""  # set when the service could not serve this frame ("code: message")
    rule: str = ""  # object requests: the rule the service ordered the grasps on each instance by

    def age_s(self, now_ns: int | None = None) -> float:
        """Seconds since the frame was captured (client clock)."""
        return ((time.time_ns() if now_ns is None else now_ns) - self.capture_time_ns) / NS_PER_S

    def __len__(self) -> int:
        return len(self.scores)


def from_result(result, received_ns: int | None = None) -> GraspCandidates:
    """A ``grasp.v1.GraspResult`` message -> :class:`GraspCandidates`."""
    rects = np.array(
        [[g.center.x, g.center.y, g.width, g.height, g.angle] for g in result.grasps], dtype=np.float64
    ).reshape(-1, 5)
    scores = np.array([g.score for g in result.grasps], dtype=np.float64)
    objects = tuple(
        DetectedObject(o.label, float(o.score), tuple(float(v) for v in o.box))
        for o in result.objects
        if len(o.box) == 4
    )
    return GraspCandidates(
        frame_id=int(result.frame_id),
        capture_time_ns=int(result.capture_time_ns),
        rects=rects,
        scores=scores,
        width=int(result.width),
        height=int(result.height),
        model=result.model,
        model_version=result.model_version,
        objects=objects,
        found=bool(result.found),
        received_ns=time.time_ns() if received_ns is None else received_ns,
        dropped_before=int(result.dropped_before),
        error=f"{result.error.code}: {result.error.message}" if result.HasField("error") else "",
        rule=result.rule,
    )
