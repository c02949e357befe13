"""Object-conditioned grasping: keep the grasps on detected instances of a requested class (numpy).

The paper's case study: a detector finds the requested tool, the grasp network
ranks grasps over the whole frame, and the grasp picked is the best one on
the tool.  Here:

* a grasp is *on* an instance when its centre lies inside the instance's box
  shrunk by ``shrink`` (a fraction of the box's width / height taken off each
  side; 0 keeps the plain box).  The detector gives boxes, not masks, so a
  slightly shrunk box drops grasps on the box's corners, which often lie on
  the table or a neighbour.  A grasp whose centre is inside several boxes of
  the class goes to the one whose centre is nearest (relative to box size);
* instances are ranked by detection confidence;
* on each instance, grasps are ordered by ``rule``: ``highest_score`` (the
  paper's choice) or ``nearest_centroid`` (nearest the box centre first);
  the first is the chosen grasp;
* absent class: ``found = False`` and no grasps (the "visual warning"); a
  class the detector does not know raises :class:`UnknownObjectError`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from grasp.objdet_post import ObjectBoxes
from grasp.postprocess import grasps_to_json

RULES = ("highest_score", "nearest_centroid")
DEFAULT_RULE = "highest_score"
DEFAULT_SHRINK = 0.1
MAX_SHRINK = 0.5


class UnknownObjectError(ValueError):
    """The requested object class is not one the detector knows."""

    def __init__(self, name: str, classes: tuple[str, ...] | list[str]) -> None:
        self.name, self.classes = name, tuple(classes)
        super().__init__(f"unknown object {name!r}; the detector knows {', '.join(self.classes) or 'no classes'}")


@dataclass(frozen=True)
class ObjectInstance:
    """One detected instance: class name, ``box (ndarray[4])`` x0, y0, x1, y1 frame px, detection score."""

    cls: str
    box: np.ndarray
    score: float

    @property
    def centroid(self) -> np.ndarray:
        return np.array([(self.box[0] + self.box[2]) / 2, (self.box[1] + self.box[3]) / 2])

    def to_json(self) -> dict:
        return {"class": self.cls, "box": [float(v) for v in self.box], "score": float(self.score)}


@dataclass(frozen=True)
class InstanceGrasps:
    """The grasps on one instance, ordered by the rule: ``rects (ndarray[M, 5])``, ``scores (M,)``.

    ``indices (M,)`` are the grasps' positions in the input ranking.
    """

    instance: ObjectInstance
    rects: np.ndarray
    scores: np.ndarray
    indices: np.ndarray

    @property
    def chosen(self) -> int | None:
        """Input index of the chosen grasp, None when no grasp lies on the instance."""
        return int(self.indices[0]) if len(self.indices) else None


@dataclass(frozen=True)
class ObjectQuery:
    """The answer for one requested object: ``found`` when at least one instance was detected."""

    name: str
    rule: str
    instances: list[InstanceGrasps] = field(default_factory=list)

    @property
    def found(self) -> bool:
        return bool(self.instances)

    @property
    def rects(self) -> np.ndarray:
        """All grasps (G, 5): instances by detection confidence, each's grasps in rule order."""
        parts = [g.rects for g in self.instances]
        return np.concatenate(parts).reshape(-1, 5) if parts else np.zeros((0, 5))

    @property
    def scores(self) -> np.ndarray:
        parts = [g.scores for g in self.instances]
        return np.concatenate(parts) if parts else np.zeros(0)

    @property
    def chosen(self) -> tuple[np.ndarray, float, ObjectInstance] | None:
        """The grasp to act on (rect (5,), score, instance): the chosen grasp of the most confident instance
        that has one; None when there is none."""
        for g in self.instances:
            if len(g.scores):
                return g.rects[0], float(g.scores[0]), g.instance
        return None

    @property
    def message(self) -> str:
        if not self.found:
            return f"no {self.name} detected"
        if self.chosen is None:
            return f"{self.name} detected ({len(self.instances)}) but no grasp lies on it"
        return f"{self.name}: {len(self.instances)} detected"

    def limited(self, per_instance: int) -> ObjectQuery:
        """The same answer with at most ``per_instance`` grasps on each instance (the first in rule order)."""
        k = per_instance
        return ObjectQuery(self.name, self.rule, [
            InstanceGrasps(g.instance, g.rects[:k], g.scores[:k], g.indices[:k]) for g in self.instances])

    def grasps_json(self) -> list[dict]:
        """Grasp records (``grasp.postprocess.grasps_to_json``) each tagged with ``"object"``."""
        out = []
        for g in self.instances:
            obj = g.instance.to_json()
            for rec in grasps_to_json(g.rects, g.scores):
                rec["object"] = obj
                out.append(rec)
        return out

    def to_json(self) -> dict:
        return {
            "object": self.name,
            "found": self.found,
            "rule": self.rule,
            "message": self.message,
            "objects": [g.instance.to_json() for g in self.instances],
            "grasps": self.grasps_json(),
        }


def shrink_box(box: np.ndarray, shrink: float) -> np.ndarray:
    """Box (4,) with ``shrink`` x its width / height taken off each side."""
    x0, y0, x1, y1 = (float(v) for v in box)
    dx, dy = (x1 - x0) * shrink, (y1 - y0) * shrink
    return np.array([x0 + dx, y0 + dy, x1 - dx, y1 - dy])


def centres_in_box(rects: np.ndarray, box: np.ndarray, shrink: float = 0.0) -> np.ndarray:
    """Whether each grasp centre of rects (N, 5) lies inside box (4,) shrunk by ``shrink``; (N,) bool."""
    r = np.asarray(rects, dtype=np.float64).reshape(-1, 5)
    x0, y0, x1, y1 = shrink_box(box, shrink)
    return (r[:, 0] >= x0) & (r[:, 0] <= x1) & (r[:, 1] >= y0) & (r[:, 1] <= y1)


def order_grasps(rects: np.ndarray, scores: np.ndarray, box: np.ndarray, rule: str) -> np.ndarray:
    """Order (M,) of grasps (M, 5) on one box by ``rule`` (best first)."""
    if rule == "highest_score":
        return np.argsort(-np.asarray(scores), kind="stable")
    if rule == "nearest_centroid":
        c = np.array([(box[0] + box[2]) / 2, (box[1] + box[3]) / 2])
        d = np.hypot(rects[:, 0] - c[0], rects[:, 1] - c[1])
        return np.lexsort((-np.asarray(scores), d))
    raise ValueError(f"unknown selection rule {rule!r}; choose from {RULES}")


def select_object_grasps(
    detections: ObjectBoxes,
    rects: np.ndarray,
    scores: np.ndarray,
    name: str,
    rule: str = DEFAULT_RULE,
    shrink: float = DEFAULT_SHRINK,
    min_detection: float = 0.0,
) -> ObjectQuery:
    """Grasps (N, 5) frame px with scores (N,) on the detected instances of class ``name``.

    ``detections`` are in the same frame pixels.  Raises :class:`UnknownObjectError`
    when ``name`` is not one of ``detections.classes`` (when the detector lists its classes).
    """
    if rule not in RULES:
        raise ValueError(f"unknown selection rule {rule!r}; choose from {RULES}")
    if not 0.0 <= shrink < MAX_SHRINK:
        raise ValueError(f"shrink must be in [0, {MAX_SHRINK}), got {shrink}")
    if detections.classes and name not in detections.classes:
        raise UnknownObjectError(name, detections.classes)
    rects = np.asarray(rects, dtype=np.float64).reshape(-1, 5)
    scores = np.asarray(scores, dtype=np.float64).reshape(-1)
    dets = detections.of_class(name)
    order = np.argsort(-dets.scores, kind="stable")
    instances = [
        ObjectInstance(name, np.asarray(dets.boxes[i], dtype=np.float64), float(dets.scores[i]))
        for i in order
        if dets.scores[i] >= min_detection
    ]
    # assign each grasp to at most one instance: the nearest (relative to size) box containing its centre
    owner = np.full(len(rects), -1)
    best = np.full(len(rects), np.inf)
    for k, inst in enumerate(instances):
        inside = centres_in_box(rects, inst.box, shrink)
        size = np.maximum(inst.box[2:] - inst.box[:2], 1e-6)
        rel = np.hypot((rects[:, 0] - inst.centroid[0]) / size[0], (rects[:, 1] - inst.centroid[1]) / size[1])
        take = inside & (rel < best)
        owner[take], best[take] = k, rel[take]
    out = []
    for k, inst in enumerate(instances):
        idx = np.nonzero(owner == k)[0]
        o = order_grasps(rects[idx], scores[idx], inst.box, rule)
        out.append(InstanceGrasps(inst, rects[idx][o], scores[idx][o], idx[o]))
    return ObjectQuery(name, rule, out)
