"""Physics-verified grasp labels: candidate rectangles per object, each executed, written in Cornell's format.

Candidates for each visible object (image pixels, ``grasp.geometry`` convention):

* **antipodal**: a point on the object's mask boundary, a ray along the inward
  normal to where it leaves the mask, kept if the normal there is opposite
  within :data:`ANTIPODAL_CONE` and both finger landing spots (just outside the
  contacts) are not higher than the grasp depth read from the depth image
  (no collision on the way down);
* **random**: centre uniform on the object's mask, angle uniform, width uniform
  in the gripper's range;
* **model**: a grasp net's own top-ranked rectangles (on-policy: the grasps the
  net would execute, so its failures become its -1 labels), the target being
  the object under the centre (none: anything lifted counts).

Every candidate is executed (:func:`sim.trial.execute`, the target being that
object); successes become positives (``cpos.txt``) and failures negatives
(``cneg.txt``) beside ``r.png`` (RGB) and ``d.tiff`` (float32 depth in metres,
0 = hole), so :class:`grasp.data.CornellDataset` reads them.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from grasp.geometry import to_corners, wrap_angle
from sim.defaults import DEFAULT_ANTIPODAL, DEFAULT_RANDOM
from sim.gripper import FINGER_THICKNESS, MAX_OPENING, OPEN_MARGIN, SIM_FINGERS, Fingers
from sim.scene import TABLE_Z, Observation, SceneSpec, World
from sim.trial import TrialResult, execute, scene_layout

# Jaw size written into the labels (pixels).  The simulated jaw is the Baxter
# finger (1.35 cm, ~8 px); labels use the Cornell crops' median jaw size so
# that they mix with the Cornell training data without shifting its statistics.
LABEL_JAW_PX = 18.0
LABEL_PAD_PX = 4.0  # added to the contact distance: the rectangle spans the object like Cornell's
ANTIPODAL_CONE = np.deg2rad(25.0)
MIN_WIDTH_PX = 8.0
MIN_OBJECT_PIXELS = 40
NORMAL_BLUR_SIGMA = 2.0
LANDING_TOLERANCE = 0.005  # m: a finger landing spot may be this much above the grasp depth
ANTIPODAL_TRIES_PER_CANDIDATE = 30
SIM_ID_OFFSET = 100000  # sample ids pcd100000... never collide with Cornell's (< 10000)


@dataclass
class Candidate:
    """A rectangle (5,) in image pixels for scene object ``target``; ``kind`` antipodal, random or model.

    ``rect`` is what is executed.  A model's exported widths are its own times its ``opening_scale``; its
    label (:attr:`label`) divides that back out, so a net trained on it and exported with the same scale
    executes what was tried.
    """

    rect: np.ndarray
    target: int | None
    kind: str
    opening_scale: float = 1.0

    @property
    def label(self) -> np.ndarray:
        """The rectangle (5,) written into the Cornell-format labels."""
        out = np.array(self.rect, dtype=np.float64)
        out[2] /= self.opening_scale
        return out


@dataclass
class LabelledScene:
    """Observation, candidates and their trial results for one scene."""

    spec: SceneSpec
    observation: Observation
    candidates: list[Candidate]
    results: list[TrialResult]

    @property
    def positives(self) -> np.ndarray:
        """Successful rectangles (N, 5)."""
        return _stack([c.label for c, r in zip(self.candidates, self.results, strict=True) if r.success])

    @property
    def negatives(self) -> np.ndarray:
        """Failed rectangles (M, 5)."""
        return _stack([c.label for c, r in zip(self.candidates, self.results, strict=True) if not r.success])


def _stack(rects: list[np.ndarray]) -> np.ndarray:
    return np.array(rects, dtype=np.float64).reshape(-1, 5)


def _max_width_px(obs: Observation) -> float:
    return (MAX_OPENING - OPEN_MARGIN) / obs.camera.metres_per_pixel(TABLE_Z)


def random_candidates(
    obs: Observation, index: int, n: int, rng: np.random.Generator, jaw_px: float = LABEL_JAW_PX
) -> list[Candidate]:
    """``n`` random rectangles centred on object ``index``'s visible mask."""
    ys, xs = np.nonzero(obs.object_mask(index))
    if xs.size == 0:
        return []
    out = []
    hi = _max_width_px(obs)
    for _ in range(n):
        k = int(rng.integers(xs.size))
        rect = np.array(
            [
                xs[k] + rng.random(),
                ys[k] + rng.random(),
                rng.uniform(MIN_WIDTH_PX, hi),
                jaw_px,
                rng.uniform(-np.pi / 2, np.pi / 2),
            ]
        )
        out.append(Candidate(rect, index, "random"))
    return out


def _inward_normals(mask: np.ndarray) -> np.ndarray:
    """Unit inward normals (H, W, 2) of a boolean mask (x, y image axes; 0 where the mask is flat)."""
    m = cv2.GaussianBlur(mask.astype(np.float32), (0, 0), NORMAL_BLUR_SIGMA)
    gy, gx = np.gradient(m)
    mag = np.hypot(gx, gy)
    return np.stack([gx, gy], axis=-1) / np.maximum(mag, 1e-9)[..., None]


def antipodal_candidates(
    obs: Observation, index: int, n: int, rng: np.random.Generator, jaw_px: float = LABEL_JAW_PX
) -> list[Candidate]:
    """Up to ``n`` antipodal rectangles on object ``index`` from its mask and the depth image."""
    mask = obs.object_mask(index)
    if mask.sum() < MIN_OBJECT_PIXELS:
        return []
    contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    boundary = np.concatenate([c.reshape(-1, 2) for c in contours], axis=0)  # (P, 2) x, y pixel indices
    normals = _inward_normals(mask)
    heights = obs.heights
    h, w = mask.shape
    max_w = _max_width_px(obs)
    mpp = obs.camera.metres_per_pixel(TABLE_Z)
    finger_offset_px = (OPEN_MARGIN / 2 + FINGER_THICKNESS / 2) / mpp  # finger centre beyond each contact
    out: list[Candidate] = []
    for _ in range(n * ANTIPODAL_TRIES_PER_CANDIDATE):
        if len(out) >= n:
            break
        px, py = boundary[int(rng.integers(len(boundary)))]
        normal = normals[py, px]
        if not np.any(normal):
            continue
        normal = _jitter(normal, rng)
        start = np.array([px + 0.5, py + 0.5])
        exit_point = _exit(mask, start, normal, max_w)
        if exit_point is None:
            continue
        qx, qy = np.clip(exit_point.astype(int), 0, [w - 1, h - 1])
        n_out = -normals[qy, qx]
        if not np.any(n_out) or np.dot(n_out, normal) < np.cos(ANTIPODAL_CONE):
            continue
        width = float(np.linalg.norm(exit_point - start)) + LABEL_PAD_PX
        if width < MIN_WIDTH_PX or width > max_w:
            continue
        centre = (start + exit_point) / 2
        theta = float(wrap_angle(np.arctan2(-normal[1], normal[0])))
        rect = np.array([centre[0], centre[1], width, jaw_px, theta])
        if not _landing_clear(rect, heights, obs, finger_offset_px):
            continue
        out.append(Candidate(rect, index, "antipodal"))
    return out


def model_candidates(
    obs: Observation, rects: np.ndarray, opening_scale: float = 1.0, jaw_px: float = LABEL_JAW_PX
) -> list[Candidate]:
    """A model's ranked rectangles (N, 5) in frame pixels as candidates, their jaw size set to ``jaw_px``.

    The target is the object under each centre, or ``None`` (any lifted object counts) over the table.
    """
    h, w = obs.mask.shape
    out = []
    for rect in np.asarray(rects, dtype=np.float64).reshape(-1, 5):
        x, y = (int(np.clip(np.floor(v), 0, n - 1)) for v, n in ((rect[0], w), (rect[1], h)))
        index = int(obs.mask[y, x]) - 1
        out.append(Candidate(np.array([*rect[:3], jaw_px, rect[4]]), index if index >= 0 else None, "model",
                             opening_scale))
    return out


def _jitter(normal: np.ndarray, rng: np.random.Generator, max_angle: float = np.deg2rad(8)) -> np.ndarray:
    a = rng.uniform(-max_angle, max_angle)
    c, s = np.cos(a), np.sin(a)
    return np.array([c * normal[0] - s * normal[1], s * normal[0] + c * normal[1]])


def _exit(mask: np.ndarray, start: np.ndarray, direction: np.ndarray, max_len: float) -> np.ndarray | None:
    """Where a ray from ``start`` along ``direction`` last leaves ``mask`` within ``max_len`` pixels.

    The ray must enter the mask first; the exit is the last mask pixel along
    it (so a gap inside the object, e.g. between a mug's walls, is spanned).
    """
    h, w = mask.shape
    t = np.arange(0.5, max_len, 0.5)
    pts = start + t[:, None] * direction
    ix, iy = np.floor(pts[:, 0]).astype(int), np.floor(pts[:, 1]).astype(int)
    ok = (ix >= 0) & (ix < w) & (iy >= 0) & (iy < h)
    inside = np.zeros(t.shape, dtype=bool)
    inside[ok] = mask[iy[ok], ix[ok]]
    if not inside[:4].any() or not inside.any():
        return None
    last = int(np.flatnonzero(inside)[-1])
    if last == len(t) - 1:
        return None  # still inside at the gripper's widest opening
    return pts[last]


def _landing_clear(rect: np.ndarray, heights: np.ndarray, obs: Observation, offset_px: float) -> bool:
    """Whether both fingers can land (``offset_px`` beyond the rectangle's ends) below the grasp depth."""
    pose = obs.plan(rect)
    cx, cy, w, _, theta = rect
    u = np.array([np.cos(theta), -np.sin(theta)])
    h, wd = heights.shape
    for side in (-1.0, 1.0):
        spot = np.array([cx, cy]) + side * u * (w / 2 + offset_px)
        x, y = int(np.floor(spot[0])), int(np.floor(spot[1]))
        if not (0 <= x < wd and 0 <= y < h):
            return False
        patch = heights[max(y - 1, 0) : y + 2, max(x - 1, 0) : x + 2]
        patch = patch[np.isfinite(patch)]
        if patch.size and patch.max() > pose.position[2] + LANDING_TOLERANCE:
            return False
    return True


def label_scene(
    world: World,
    spec: SceneSpec,
    rng: np.random.Generator,
    n_antipodal: int = DEFAULT_ANTIPODAL,
    n_random: int = DEFAULT_RANDOM,
    jaw_px: float = LABEL_JAW_PX,
    fingers: Fingers = SIM_FINGERS,
    propose: Callable[[Observation], list[Candidate]] | None = None,
) -> LabelledScene:
    """Render ``spec``, propose candidates for every visible object and execute each one with ``fingers``.

    ``propose`` adds candidates of its own for the whole view (a model's, :func:`model_candidates`) after the
    per-object ones, so it leaves those and their random draws unchanged.  The candidates do not depend on
    ``fingers``: the same scene labelled with two grippers has the same rectangles, and only their outcomes
    differ.
    """
    world.build(spec)
    obs = world.render()
    candidates: list[Candidate] = []
    for index in sorted(obs.visible_objects(MIN_OBJECT_PIXELS)):
        candidates += antipodal_candidates(obs, index, n_antipodal, rng, jaw_px)
        candidates += random_candidates(obs, index, n_random, rng, jaw_px)
    if propose is not None:
        candidates += propose(obs)
    layout = scene_layout(world, spec) if len(spec.objects) > 1 else None
    results = [execute(world, spec, obs.plan(c.rect, fingers), c.target, layout) for c in candidates]
    return LabelledScene(spec, obs, candidates, results)


# --- Cornell-format files ---
def sample_stem(index: int) -> str:
    """File stem of generated sample ``index`` (group id = SIM_ID_OFFSET + index)."""
    return f"pcd{SIM_ID_OFFSET + index:06d}"


def format_rects(rects: np.ndarray) -> str:
    """Rectangles (N, 5) as Cornell label text: 4 ``x y`` lines per rectangle, p0 -> p1 the opening edge."""
    lines = [f"{x:.3f} {y:.3f}" for c in to_corners(rects) for x, y in c] if len(rects) else []
    return "".join(line + "\n" for line in lines)


def encode_cornell(
    stem: str,
    rgb: np.ndarray,
    depth: np.ndarray,
    positives: np.ndarray,
    negatives: np.ndarray,
) -> dict[str, bytes]:
    """The files of one sample as bytes, in writing order: ``{stem}r.png``, ``d.tiff``, ``cneg.txt``, ``cpos.txt``.

    ``cpos.txt`` comes last: written last (:func:`write_files`), its presence marks a complete sample.
    """
    return {
        f"{stem}r.png": _encode_image(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)),
        f"{stem}d.tiff": _encode_image(".tiff", depth.astype(np.float32)),
        f"{stem}cneg.txt": format_rects(negatives).encode(),
        f"{stem}cpos.txt": format_rects(positives).encode(),
    }


def write_files(folder: str | Path, files: dict[str, bytes]) -> None:
    """Write ``files`` (name -> bytes) under ``folder`` in their order, each atomically (temp file + rename)."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    for name, data in files.items():
        path = folder / name
        tmp = path.with_name(f".tmp{os.getpid()}-{name}")
        tmp.write_bytes(data)
        os.replace(tmp, path)


def write_cornell(
    folder: str | Path,
    stem: str,
    rgb: np.ndarray,
    depth: np.ndarray,
    positives: np.ndarray,
    negatives: np.ndarray,
) -> Path:
    """Write ``{stem}r.png``, ``d.tiff``, ``cneg.txt`` and, last, ``cpos.txt`` (atomically, each file).

    ``cpos.txt`` is written last so that its presence marks a complete sample.
    """
    write_files(folder, encode_cornell(stem, rgb, depth, positives, negatives))
    return Path(folder) / f"{stem}cpos.txt"


def _encode_image(ext: str, image: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(ext, image)
    if not ok:
        raise OSError(f"cannot encode a {ext} image of shape {image.shape}")
    return buf.tobytes()
