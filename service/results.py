"""What one request produced, and its JSON body: ranked grasps (:class:`Detection`) or the grasps on
a requested object (:class:`ObjectDetection`).  The gRPC replies are built from the same objects
(``service.grpc_server``)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from grasp.objects import ObjectQuery
from grasp.postprocess import grasps_to_json
from service.engine import ModelInfo


@dataclass(frozen=True)
class Timing:
    """Milliseconds per stage; ``decode`` includes framing the network input."""

    decode: float
    queue: float
    inference: float
    postprocess: float
    total: float


@dataclass(frozen=True)
class Detection:
    """Ranked grasps in frame pixels: rects (N, 5), scores (N,), best first."""

    model: ModelInfo
    width: int
    height: int
    rects: np.ndarray
    scores: np.ndarray
    timing: Timing
    frame: np.ndarray  # the decoded RGB frame (H, W, 3), for rendering

    def to_json(self) -> dict:
        """The ``POST /grasps`` response body."""
        return {
            "model": self.model.alias,
            "model_version": self.model.version,
            "image": {"width": self.width, "height": self.height},
            "grasps": grasps_to_json(self.rects, self.scores),
            "timing_ms": {k: round(v, 3) for k, v in vars(self.timing).items()},
        }


@dataclass(frozen=True)
class ObjectDetection:
    """Grasps on the detected instances of the requested object (``POST /grasps?object=``).

    ``query`` holds at most the request's ``top_k`` grasps per instance, in rule order.
    """

    grasps: Detection  # all ranked grasps of the frame (the candidates)
    detector: ModelInfo
    query: ObjectQuery
    detect_ms: float

    def to_json(self) -> dict:
        """The response body: ``found``, ``objects`` (instances by confidence), grasps tagged with their object."""
        body = self.grasps.to_json()
        body.update(self.query.to_json())
        body.update({"detector": self.detector.alias, "detector_version": self.detector.version})
        body["timing_ms"]["detect_objects"] = round(self.detect_ms, 3)
        return body
