"""Grasp planners for evaluation: a model (ONNX file or the HTTP service) and two mask baselines.

Every planner maps an :class:`sim.scene.Observation` to one rectangle (5,) in
the frame's pixels (``grasp.geometry`` convention), or ``None`` when it has no
grasp.  The baselines use the privileged segmentation that the networks do not
have:

* ``random``: centre uniform on the visible object pixels, angle uniform,
  width uniform in the gripper's range;
* ``heuristic``: the largest visible object, centre = its mask centroid,
  opening along the short axis of its minimum-area rectangle, width = that
  short side plus a pad.
"""

from __future__ import annotations

import json
import urllib.error
import urllib.parse
import urllib.request
from pathlib import Path
from typing import Protocol

import cv2
import numpy as np

from grasp import manifest
from grasp.framing import frame_to_input
from grasp.geometry import wrap_angle
from grasp.onnx_contract import INPUT_NAME, OUTPUT_NAMES, open_session
from grasp.postprocess import Ranked, rank_grasps
from sim.camera import frame_scale
from sim.labels import LABEL_JAW_PX, LABEL_PAD_PX, MIN_OBJECT_PIXELS, MIN_WIDTH_PX, random_candidates
from sim.scene import Observation

DEFAULT_OBJECT_SCALE = 0.7  # the contract's object_scale when a model does not record one
DEFAULT_TOP_K = 5
HTTP_TIMEOUT_S = 30.0


class Planner(Protocol):
    name: str

    def plan(self, obs: Observation, rng: np.random.Generator) -> np.ndarray | None:
        """One rectangle (5,) in frame pixels, or None."""


class OnnxModel:
    """An ONNX grasp model following the contract: ``image`` [N,3,S,S] RGB 0..255 -> ``rects``, ``scores``."""

    def __init__(
        self, path: str | Path, top_k: int = DEFAULT_TOP_K, min_score: float = 0.0, threads: int = 1
    ) -> None:
        self.session = open_session(path, intra_op_threads=threads, spinning=True)
        meta = self.session.get_modelmeta().custom_metadata_map
        shape = self.session.get_inputs()[0].shape
        self.input_size = int(meta.get("input_size") or shape[-1])
        self.object_scale = float(meta.get("object_scale") or DEFAULT_OBJECT_SCALE)
        # the factor the exported widths already carry (MultiGraspConfig.opening_scale)
        self.opening_scale = float(json.loads(meta.get("config") or "{}").get("opening_scale", 1.0))
        self.metadata = dict(meta)
        self.top_k, self.min_score = top_k, min_score
        self.path = Path(path)

    def predict(self, rgb: np.ndarray, metres_per_pixel: float | None = None) -> Ranked:
        """Ranked grasps (frame pixels) for an RGB frame (H, W, 3) uint8 rendered by a sim camera.

        ``metres_per_pixel``: the frame's at the table, as its cell's calibration reports
        (``Observation.calibration``); None: the nominal camera's.
        """
        net, framing = frame_to_input(rgb, self.input_size, scale=self.scale(metres_per_pixel))
        x = np.ascontiguousarray(net.transpose(2, 0, 1)[None].astype(np.float32))
        rects, scores = self.session.run(list(OUTPUT_NAMES), {INPUT_NAME: x})
        ranked = rank_grasps(rects[0], scores[0], top_k=self.top_k, min_score=self.min_score)
        return Ranked(framing.to_frame(ranked.rects), ranked.scores)


    def scale(self, metres_per_pixel: float | None) -> float:
        """Network px per frame px for a frame of ``metres_per_pixel`` (None: the nominal camera's)."""
        return frame_scale(self.object_scale, metres_per_pixel)


class ServiceModel:
    """The running grasp service: ``POST {url}/grasps?model=..&top_k=..&scale=..`` with the PNG as the body.

    ``scale`` (network px per uploaded px) is passed explicitly so the service
    maps the sim frame as :class:`OnnxModel` does.  ``model`` None: the shipped
    manifest's default (``grasp.manifest.default_alias``).
    """

    def __init__(
        self,
        url: str,
        model: str | None = None,
        top_k: int = DEFAULT_TOP_K,
        object_scale: float = DEFAULT_OBJECT_SCALE,
        timeout: float = HTTP_TIMEOUT_S,
    ) -> None:
        self.url = url.rstrip("/")
        self.model = model or manifest.default_alias()
        self.top_k, self.timeout = top_k, timeout
        self.object_scale = object_scale

    def predict(self, rgb: np.ndarray, metres_per_pixel: float | None = None) -> Ranked:
        """As :meth:`OnnxModel.predict`, through the service."""
        ok, png = cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        if not ok:
            raise RuntimeError("cannot encode the frame as PNG")
        scale = frame_scale(self.object_scale, metres_per_pixel)
        query = urllib.parse.urlencode({"model": self.model, "top_k": self.top_k, "scale": scale})
        req = urllib.request.Request(
            f"{self.url}/grasps?{query}",
            data=png.tobytes(),
            method="POST",
            headers={"Content-Type": "image/png"},
        )
        try:
            with urllib.request.urlopen(req, timeout=self.timeout) as resp:
                body = json.loads(resp.read())
        except urllib.error.HTTPError as exc:
            raise RuntimeError(f"{self.url}/grasps answered {exc.code}: {exc.read()[:300]!r}") from exc
        except urllib.error.URLError as exc:
            raise RuntimeError(f"cannot reach the grasp service at {self.url}: {exc.reason}") from exc
        grasps = body.get("grasps", [])
        rects = np.array(
            [[*g["center"], g["width"], g["height"], g["angle"]] for g in grasps], dtype=np.float64
        )
        scores = np.array([g["score"] for g in grasps], dtype=np.float64)
        return Ranked(rects.reshape(-1, 5), scores)


class ModelPlanner:
    """The top-ranked grasp of a model (:class:`OnnxModel` or :class:`ServiceModel`)."""

    def __init__(self, model: OnnxModel | ServiceModel, name: str = "model") -> None:
        self.model, self.name = model, name

    def plan(self, obs: Observation, rng: np.random.Generator) -> np.ndarray | None:
        ranked = self.model.predict(obs.rgb, obs.calibration)
        return ranked.rects[0] if len(ranked.rects) else None


class RandomPlanner:
    """Random rectangles on the visible object masks (privileged segmentation)."""

    name = "random"

    def plan(self, obs: Observation, rng: np.random.Generator) -> np.ndarray | None:
        visible = obs.visible_objects()
        if not visible:
            return None
        ys, xs = np.nonzero(obs.mask > 0)
        k = int(rng.integers(xs.size))  # a pixel uniform over all objects: objects weighted by area
        index = int(obs.mask[ys[k], xs[k]]) - 1
        return random_candidates(obs, index, 1, rng)[0].rect


class HeuristicPlanner:
    """Largest visible object: mask centroid + minimum-area-rectangle short axis (privileged segmentation)."""

    name = "heuristic"

    def plan(self, obs: Observation, rng: np.random.Generator) -> np.ndarray | None:
        visible = obs.visible_objects(MIN_OBJECT_PIXELS) or obs.visible_objects()
        return mask_heuristic(obs.object_mask(visible[0])) if visible else None


def mask_heuristic(mask: np.ndarray, jaw_px: float = LABEL_JAW_PX) -> np.ndarray:
    """The heuristic rectangle (5,) for one object mask (H, W) bool."""
    ys, xs = np.nonzero(mask)
    points = np.column_stack([xs, ys]).astype(np.float32)
    (_, _), (a, b), angle = cv2.minAreaRect(points)
    # cv2: side ``a`` lies along (cos angle, sin angle) in y-down pixels; ours: (cos t, -sin t).
    theta = -np.deg2rad(angle) if a <= b else -np.deg2rad(angle) + np.pi / 2
    width = max(min(a, b) + LABEL_PAD_PX, MIN_WIDTH_PX)
    return np.array([xs.mean() + 0.5, ys.mean() + 0.5, width, jaw_px, float(wrap_angle(theta))])
