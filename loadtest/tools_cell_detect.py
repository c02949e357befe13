"""The object detector on the simulated robot cell's camera frames: mAP, per-tool recall and the absent-tool
scores that choose its confidence threshold.

Tool scenes (``sim.tool_scenes``, split ``heldout``, indices ``start .. start + scenes - 1``) are rebuilt on the
cell's table exactly as ``robot pick --sim --object`` does (:func:`sim.cell.tools.place_tool_scene`),
rendered by the calibrated camera (640x480), and the detector runs on each frame as the service frames it:
``letterbox`` (the whole frame fitted into the input) and ``physical`` (the frame at the calibration's
metres per pixel carried to the detector's training scale, :meth:`grasp.objdet_post.DetectorInfo.frame_scale`).
Ground truth: each tool's box from the camera's segmentation.

Threshold rule (``--choose``): on validation scenes (``sim.defaults.VALIDATION_TOOL_SCENE_START``, disjoint
from the held-out scenes the figures use and from the training split), a request for a tool that is not in
view is "found" when a detection of that class scores at least the threshold; the chosen threshold is the
lowest on a 0.01 grid above every such absent-tool score, so no absent-tool validation request is found;
``chosen_thresholds``: the same rule per requested class (:func:`grasp.evaluation.detection.per_class_thresholds`,
the global one for a class never absent), stamped as the detector's ``conf_thresholds`` (objdet v3).

``python loadtest/tools_cell_detect.py --start 50000 --scenes 150 --choose --out runs/tools/validation.json``
"""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
from reports import write_sheet
from tqdm import tqdm

from grasp import manifest
from grasp.evaluation.detection import class_ap, no_false_found_threshold, per_class_thresholds
from grasp.framing import DEFAULT_SCALE, scale_for
from grasp.objdet_post import NMS_CLASS, NMS_MODES, OnnxObjectDetector
from robot.calibration import load_calibration
from sim.cell.tool_frames import tool_boxes
from sim.cell.tools import place_tool_scene
from sim.cell.world import SimWorld, stdout_to_stderr
from sim.defaults import VALIDATION_TOOL_SCENE_START
from sim.tool_scenes import ToolWorld, make_tool_scene, scene_seed

MAP_CONF = 0.01  # detections kept for mAP and the per-class top scores
IOU = 0.5
KEEP_CONF = 0.05  # detections written per frame (class, score, box) for later analysis
SHEET_MAX, SHEET_COLUMNS, SHEET_SCALE = 12, 4, 0.5  # --sheet: frames, per row, size (of 640x480)
TRUTH_BGR, FOUND_BGR, SHEET_FONT = (60, 200, 60), (40, 40, 230), 1.0
FRAMINGS = ("letterbox", "physical")


def _tile(rgb: np.ndarray, truth: list, found, info) -> np.ndarray:
    """A frame with its tools' boxes (green) and the detections kept at the detector's thresholds (red)."""
    img = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
    for _, b in truth:
        cv2.rectangle(img, (int(b[0]), int(b[1])), (int(b[2]), int(b[3])), TRUTH_BGR, 2)
    keep = found.scores >= info.thresholds()[found.class_ids]
    for b, sc, k in zip(found.boxes[keep], found.scores[keep], found.class_ids[keep], strict=True):
        cv2.rectangle(img, (int(b[0]), int(b[1])), (int(b[2]), int(b[3])), FOUND_BGR, 2)
        cv2.putText(
            img,
            f"{info.classes[int(k)]} {sc:.2f}",
            (int(b[0]), max(int(b[1]) - 4, 12)),
            cv2.FONT_HERSHEY_SIMPLEX,
            SHEET_FONT,
            FOUND_BGR,
            2,
            cv2.LINE_AA,
        )
    cv2.putText(
        img,
        ", ".join(sorted({c for c, _ in truth})),
        (8, img.shape[0] - 10),
        cv2.FONT_HERSHEY_SIMPLEX,
        SHEET_FONT,
        TRUTH_BGR,
        2,
        cv2.LINE_AA,
    )
    img = cv2.resize(img, None, fx=SHEET_SCALE, fy=SHEET_SCALE, interpolation=cv2.INTER_AREA)
    return cv2.copyMakeBorder(img, 2, 2, 2, 2, cv2.BORDER_CONSTANT, value=(255, 255, 255))


def measure(
    detector: OnnxObjectDetector,
    config: str,
    start: int,
    scenes: int,
    scale: float | None = None,
    object_scale: float | None = None,
    progress: bool = True,
    detections: bool = False,
    sheet: Path | None = None,
) -> dict:
    """Per framing: mAP@0.5 and AP per class on the cell's frames, and per scene the top score of every class
    (``object_scale``: the detector's training scale where its metadata states none; ``detections``: also each
    frame's detections and ground truth; ``sheet``: a PNG of the first frames, physical framing)."""
    calib = load_calibration(config)
    classes = list(detector.classes)
    grasp_scale = scale if scale is not None else scale_for(calib.table_metres_per_pixel())
    info = detector.info if object_scale is None else replace(detector.info, object_scale=object_scale)
    det_scale = info.frame_scale(grasp_scale, DEFAULT_SCALE)
    if det_scale is None:
        raise ValueError(f"{detector.path} states no object_scale: give --object-scale")
    scales = {"letterbox": None, "physical": det_scale}
    world = SimWorld(calib, seed=0)
    with stdout_to_stderr():
        tool_world = ToolWorld()
    preds: dict[str, list] = {f: [] for f in FRAMINGS}
    gts, rows, tiles = [], [], []
    try:
        for j in tqdm(range(start, start + scenes), desc="cell frames", disable=not progress):
            with stdout_to_stderr():
                spec = make_tool_scene(tool_world, scene_seed("heldout", j))
                world.clear_objects()
                placed = place_tool_scene(world, spec)
            truth = tool_boxes(world, placed)
            if not truth:
                continue
            rgb = world.render()[0]
            gts.append(
                (
                    np.array([b for _, b in truth], float).reshape(-1, 4),
                    np.array([classes.index(c) for c, _ in truth], int),
                )
            )
            row: dict = {"scene": j, "in_view": sorted({c for c, _ in truth}), "top": {}}
            for f in FRAMINGS:
                d = detector.detect(rgb, conf=MAP_CONF, scale=scales[f])
                preds[f].append((d.boxes, d.scores, d.class_ids))
                if sheet is not None and f == "physical" and len(tiles) < SHEET_MAX:
                    tiles.append(_tile(rgb, truth, d, info))
                row["top"][f] = {
                    c: round(float(d.scores[d.class_ids == k].max(initial=0.0)), 4) for k, c in enumerate(classes)
                }
                if detections:
                    keep = d.scores >= KEEP_CONF
                    row.setdefault("detections", {})[f] = [
                        [classes[int(k)], round(float(sc), 4), *(round(float(v), 1) for v in b)]
                        for b, sc, k in zip(d.boxes[keep], d.scores[keep], d.class_ids[keep], strict=True)
                    ]
            if detections:
                row["truth"] = [[c, *b] for c, b in truth]
            rows.append(row)
    finally:
        tool_world.close()
        world.close()
    if sheet is not None and tiles:
        write_sheet(tiles, sheet, SHEET_COLUMNS)
    out: dict = {
        "scenes": f"sim.tool_scenes heldout {start}-{start + scenes - 1} in the cell ({config})",
        "frames": len(rows),
        "grasp_scale": round(grasp_scale, 4),
        "detector_scale": {f: (round(s, 4) if s else None) for f, s in scales.items()},
        "detector": str(detector.path),
        "detector_version": detector.metadata.get("model_version"),
        "nms": detector.info.nms,
        "framings": {},
        "rows": rows,
    }
    for f in FRAMINGS:
        ap = {c: class_ap(preds[f], gts, k, IOU) for k, c in enumerate(classes)}
        valid = [v for v in ap.values() if not math.isnan(v)]
        out["framings"][f] = {
            "map50": round(float(np.mean(valid)), 4) if valid else None,
            "ap50": {c: (None if math.isnan(v) else round(v, 4)) for c, v in ap.items()},
        }
    return out


def absent_scores(rows: list[dict], framing: str) -> list[float]:
    """The top score of every class not in view, over all frames (one per absent-tool request)."""
    return [s for r in rows for c, s in r["top"][framing].items() if c not in r["in_view"]]


def absent_scores_by_class(rows: list[dict], framing: str) -> dict[str, list[float]]:
    """Per class: its top score on every frame without it in view (one per absent-tool request of it)."""
    classes = rows[0]["top"][framing] if rows else {}
    return {c: [r["top"][framing][c] for r in rows if c not in r["in_view"]] for c in classes}


def recall_at(rows: list[dict], framing: str, threshold: float) -> dict[str, float | None]:
    """Per class: the fraction of frames with it in view where a detection of it scores >= ``threshold``."""
    out: dict[str, float | None] = {}
    for c in rows[0]["top"][framing] if rows else ():
        hits = [r["top"][framing][c] >= threshold for r in rows if c in r["in_view"]]
        out[c] = round(sum(hits) / len(hits), 4) if hits else None
    return out


def at_class_thresholds(rows: list[dict], framing: str, thresholds: dict[str, float]) -> dict[str, dict]:
    """Per class at its own threshold: absent-tool requests of it, how many are found (false), its recall."""
    by_class = absent_scores_by_class(rows, framing)
    return {
        c: {
            "threshold": t,
            "absent_requests": len(by_class[c]),
            "false_found": sum(s >= t for s in by_class[c]),
            "recall": recall_at(rows, framing, t)[c],
        }
        for c, t in thresholds.items()
    }


def _join(res: dict, reports: list[Path]) -> None:
    """Append the frames of earlier reports (same detector version and NMS, other scenes) to ``res["rows"]``."""
    seen = {r["scene"] for r in res["rows"]}
    for path in reports:
        other = json.loads(path.read_text())
        other.setdefault("nms", NMS_CLASS)  # reports from before the option were class-aware
        for key in ("detector_version", "nms"):
            if other.get(key) != res[key]:
                raise SystemExit(f"{path}: {key} {other.get(key)!r}, this run's is {res[key]!r}")
        if seen & {r["scene"] for r in other["rows"]}:
            raise SystemExit(f"{path} repeats scenes of this run")
        seen |= {r["scene"] for r in other["rows"]}
        res["rows"] += other["rows"]
        res.setdefault("also", []).append({"report": str(path), "scenes": other["scenes"], "frames": other["frames"]})
    res["frames_with_also"] = len(res["rows"])


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--detector", default=str(manifest.load().path("objdet")), help="default: the shipped objdet")
    ap.add_argument("--config", default="robot/configs/sim_fixed_camera.yaml")
    ap.add_argument("--start", type=int, default=VALIDATION_TOOL_SCENE_START)
    ap.add_argument("--scenes", type=int, default=150)
    ap.add_argument("--scale", type=float, help="grasp-net frame scale (default: from the calibration)")
    ap.add_argument(
        "--object-scale",
        type=float,
        help="the detector's training scale (net px per Cornell px) where its metadata has none",
    )
    ap.add_argument("--choose", action="store_true", help="choose the threshold (validation scenes only)")
    ap.add_argument("--thresholds", default="0.25,0.3", help="also report recall / false found at these")
    ap.add_argument("--detections", action="store_true", help="also write each frame's detections and truth")
    ap.add_argument("--sheet", type=Path, help="also write a PNG of the first frames with truth and detections")
    ap.add_argument("--nms", choices=NMS_MODES, help="decode with this NMS instead of the detector's (to choose it)")
    ap.add_argument("--also", type=Path, nargs="+", default=[],
                    help="reports of this script on other validation scenes (same detector, same NMS): their "
                         "frames join this run's for the threshold choice and the recall / false-found counts")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--quiet", action="store_true")
    args = ap.parse_args(argv)
    det = OnnxObjectDetector(args.detector)
    if args.nms:
        det.info = replace(det.info, nms=args.nms)
    res = measure(
        det,
        args.config,
        args.start,
        args.scenes,
        args.scale,
        args.object_scale,
        not args.quiet,
        args.detections,
        args.sheet,
    )
    _join(res, args.also)
    for f in FRAMINGS:
        absent = absent_scores(res["rows"], f)
        stats = res["framings"][f]
        stats["absent_requests"] = len(absent)
        stats["absent_top_score"] = round(max(absent, default=0.0), 4)
        levels = [float(t) for t in args.thresholds.split(",") if t]
        if det.info.conf not in levels:
            levels.append(det.info.conf)
        if args.choose:
            stats["chosen_threshold"] = no_false_found_threshold(absent)
            levels.append(stats["chosen_threshold"])
            chosen = per_class_thresholds(
                absent_scores_by_class(res["rows"], f), list(det.classes), stats["chosen_threshold"]
            )
            stats["chosen_thresholds"] = chosen
            stats["at_chosen_thresholds"] = at_class_thresholds(res["rows"], f, chosen)
        if det.info.class_conf:  # the detector's own per-class thresholds (objdet v3)
            stats["at_detector_thresholds"] = at_class_thresholds(
                res["rows"], f, {c: det.info.conf_of(c) for c in det.classes}
            )
        stats["at"] = {
            str(t): {"false_found": sum(s >= t for s in absent), "recall": recall_at(res["rows"], f, t)}
            for t in sorted(set(levels))
        }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(res, indent=1) + "\n")
    print(json.dumps({k: v for k, v in res.items() if k != "rows"}, indent=1))


if __name__ == "__main__":
    main()
