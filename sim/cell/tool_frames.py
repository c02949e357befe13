"""Tool scenes on the simulated cell's table, as the detector sees them: a detection dataset at the cell's scale.

``python -m sim.cell.tool_frames OUT --split train --scenes 1500``

Scene ``i`` of a split (:func:`sim.tool_scenes.scene_seed`) is drawn and settled by
:func:`sim.tool_scenes.make_tool_scene`, rebuilt on the cell's table exactly as ``robot pick --sim --object``
rebuilds it (:func:`sim.cell.tools.place_tool_scene`), rendered by the calibrated camera and framed as the
service frames the detector's input for that camera (:func:`grasp.objdet_post.detector_image` at
:func:`grasp.objdet_post.detector_frame_scale`: the calibration's metres per pixel carried to the detector's
training scale).  Boxes come from the camera's segmentation (:func:`tool_boxes`), mapped into the detector image.

The layout is :mod:`grasp.data.tool_scenes`'s (``images/``, ``labels/``, ``manifest.json``), so the detector's
training reads it unchanged (``grasp train --model objdet --data`` with this folder beside the top-down one).
Splits: ``train`` (the same scene seeds as the top-down training set) and ``heldout`` indices 0-199 (the
detector's mAP set); the validation scenes (``sim.defaults.VALIDATION_TOOL_SCENE_START``) and the held-out
figures' scenes (``sim.defaults.HELDOUT_TOOL_SCENE_START``) must stay out of any dataset: :func:`write_cell_frames`
refuses them.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from grasp.data.tool_scenes import IMAGES, LABELS, MANIFEST
from grasp.framing import DEFAULT_SCALE, scale_for
from grasp.objdet_post import detector_frame_scale, detector_image
from robot.calibration import load_calibration
from sim.cell.fingers import CELL_CONFIG
from sim.cell.tools import PlacedObject, place_tool_scene
from sim.cell.world import SimWorld, stdout_to_stderr
from sim.defaults import VALIDATION_TOOL_SCENE_START
from sim.tool_scenes import TOOL_IMAGE_SIZE, ToolWorld, make_tool_scene, scene_seed

__all__ = ["tool_boxes", "write_cell_frames"]

DEFAULT_CONFIG = str(CELL_CONFIG)
DETECTOR_OBJECT_SCALE = DEFAULT_SCALE  # detector px per Cornell px of the shipped detector (objdet v2+ metadata)
MIN_BOX_SIDE_PX = 2.0  # a box narrower than this in the detector image (cut by the framing) is dropped


def tool_boxes(world: SimWorld, placed: list[PlacedObject]) -> list[tuple[str, tuple[float, float, float, float]]]:
    """Class and frame-pixel box (x0, y0, x1, y1; x1 one past the last column) of every placed tool in view."""
    seg = world.segmentation()
    out = []
    for o in placed:
        if o.cls is None:
            continue
        ys, xs = np.nonzero(seg == o.body)
        if not xs.size:  # moved out of view while the rebuilt scene settled
            continue
        out.append((o.cls, (float(xs.min()), float(ys.min()), float(xs.max() + 1), float(ys.max() + 1))))
    return out


def _to_input(box: tuple[float, ...], scale: float, pad_x: float, pad_y: float, size: int) -> list[float] | None:
    x0, y0, x1, y1 = (np.array(box) * scale + [pad_x, pad_y, pad_x, pad_y]).clip(0, size).tolist()
    return [x0, y0, x1, y1] if min(x1 - x0, y1 - y0) >= MIN_BOX_SIDE_PX else None


def write_cell_frames(
    out: str | Path,
    split: str,
    scenes: int,
    start: int = 0,
    config: str = DEFAULT_CONFIG,
    object_scale: float = DETECTOR_OBJECT_SCALE,
    size: int = TOOL_IMAGE_SIZE,
    progress: bool = True,
    edge_shift_m: float = 0.0,
) -> Path:
    """Render scenes ``start .. start + scenes - 1`` of ``split`` in the cell to ``out/<split>``; resumable.

    ``edge_shift_m`` > 0: each scene is moved by a shift drawn (from its seed) uniformly in +-``edge_shift_m``
    per axis and tools cut by the frame's edge are kept, labelled with the box of what the camera sees.
    """
    if edge_shift_m < 0:
        raise ValueError(f"edge_shift_m is a distance (m), got {edge_shift_m}")
    if split == "heldout" and start + scenes > VALIDATION_TOOL_SCENE_START:
        raise ValueError(
            f"held-out scenes from {VALIDATION_TOOL_SCENE_START} choose thresholds and give the figures: "
            f"a dataset stops before them (asked for {start}-{start + scenes - 1})"
        )
    calib = load_calibration(config)
    scale = detector_frame_scale(scale_for(calib.table_metres_per_pixel()), object_scale, DEFAULT_SCALE)
    root = Path(out) / split
    (root / IMAGES).mkdir(parents=True, exist_ok=True)
    (root / LABELS).mkdir(parents=True, exist_ok=True)
    from sim.tools import TOOL_CLASSES

    manifest = {
        "split": split,
        "config": {
            "classes": list(TOOL_CLASSES),
            "image_size": size,
            "camera": config,
            "detector_scale": scale,
            "object_scale": object_scale,
            "edge_shift_m": edge_shift_m,
        },
    }
    (root / MANIFEST).write_text(json.dumps(manifest, indent=1))
    world = SimWorld(calib, seed=0)
    with stdout_to_stderr():
        tool_world = ToolWorld()
    try:
        for i in tqdm(range(start, start + scenes), desc=f"cell tool frames {split}", disable=not progress):
            label_path = root / LABELS / f"{i:07d}.json"
            if label_path.exists():
                continue
            seed = scene_seed(split, i)
            with stdout_to_stderr():
                spec = make_tool_scene(tool_world, seed)
                world.clear_objects()
                shift = np.random.default_rng(seed).uniform(-edge_shift_m, edge_shift_m, 2) if edge_shift_m else (0, 0)
                placed = place_tool_scene(world, spec, tuple(shift), keep_cut=edge_shift_m > 0)
            img, lb = detector_image(world.render()[0], size, scale)
            objects = []
            for cls, box in tool_boxes(world, placed):
                b = _to_input(box, lb.scale, lb.pad_x, lb.pad_y, size)
                if b is not None:
                    objects.append({"cls": cls, "box": b, "frame_box": list(box)})
            cv2.imwrite(str(root / IMAGES / f"{i:07d}.png"), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
            tmp = label_path.with_suffix(".tmp")
            tmp.write_text(json.dumps({"seed": seed, "objects": objects}))
            tmp.replace(label_path)  # written last: a scene with a label file is complete
    finally:
        tool_world.close()
        world.close()
    return root


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("--split", choices=("train", "heldout"), default="train")
    ap.add_argument("--scenes", type=int, default=100)
    ap.add_argument("--start", type=int, default=0)
    ap.add_argument("--config", default=DEFAULT_CONFIG, help="the cell's calibration (camera and table)")
    ap.add_argument(
        "--object-scale",
        type=float,
        default=DETECTOR_OBJECT_SCALE,
        help="the detector's training scale (detector px per Cornell px)",
    )
    ap.add_argument(
        "--edge-shift-m",
        type=float,
        default=0.0,
        help="move each scene up to this far (m, per axis) from the table's centre and keep tools cut by the edge",
    )
    args = ap.parse_args(argv)
    try:
        print(write_cell_frames(args.out, args.split, args.scenes, args.start, args.config, args.object_scale,
                                edge_shift_m=args.edge_shift_m))
    except ValueError as e:
        raise SystemExit(f"tool_frames: {e}") from None


if __name__ == "__main__":
    main()
