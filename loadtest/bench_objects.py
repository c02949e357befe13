"""Sim benchmark of object-conditioned grasping (the paper's case study; not a test).

On fresh held-out tool scenes (``sim.tool_scenes`` split ``heldout``, scene
indices from ``--start``, beyond any dataset written for training), for each
scene one request "pick the NAME": a tool class present in the scene, or (with
probability ``--absent``) one that is not.  Per request, the frame goes to

* ``local`` (default): the ONNX detector (``grasp.objdet_post``) and the ONNX
  grasp network (``sim.planners.OnnxModel``) in this process, then
  ``grasp.objects.select_object_grasps``; or
* ``--url``: the running service, ``POST {url}/grasps?object=NAME``;

and the chosen grasp is executed in the simulation (``sim.trial.execute``, any
object may be lifted).  Reported:

* detection mAP@0.5 (and AP per class) of the detector on the scenes;
* requested-tool pick rate: the requested class was lifted; wrong-object rate:
  something else was lifted instead; not-found rate on present tools;
  absent requests answered ``found = false``;
* end-to-end latency per request (frame in -> chosen grasp out), and its parts;
* the same pick rates for baselines on the same scenes: ``unconditioned``
  (the network's top grasp, no detector), ``oracle-box`` (network grasps
  selected with the ground-truth boxes: the detector's share of failures).

Usage: python loadtest/bench_objects.py [--scenes 40] [--detector FILE]
       [--grasp-model FILE] [--rule highest_score] [--url URL] [--out runs/bench-objects]
(the detector and grasp net default to the manifest's objdet and multi, models/manifest.json)
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
import urllib.parse
import urllib.request
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np
from reports import report_path, write_sheet
from tqdm import tqdm

from grasp import manifest
from grasp.evaluation.detection import mean_average_precision
from grasp.geometry import to_corners
from grasp.objdet_post import ObjectBoxes, OnnxObjectDetector
from grasp.objects import DEFAULT_SHRINK, RULES, select_object_grasps
from sim.defaults import HELDOUT_TOOL_SCENE_START
from sim.planners import OnnxModel
from sim.tool_scenes import ToolWorld, make_tool_scene, render_tool_scene, scene_seed
from sim.trial import execute, scene_layout

REPO = Path(__file__).resolve().parents[1]
MAP_CONF = 0.01  # detections kept for mAP
GRASP_TOP_K = 100
HTTP_TIMEOUT_S = 30.0
SHEET_TILE, SHEET_COLUMNS, SHEET_MAX = 192, 6, 48
OK_BGR, BAD_BGR, BOX_BGR, RECT_BGR = (60, 200, 60), (40, 40, 230), (255, 200, 0), (255, 255, 255)
MS = 1000.0


@dataclass
class Request:
    scene: int
    requested: str
    present: bool
    found: bool
    chosen: list[float] | None
    lifted: list[str]
    requested_lifted: bool
    wrong_object: bool
    latency_ms: float
    detect_ms: float
    grasp_ms: float
    baselines: dict


def _service_request(url: str, rgb: np.ndarray, name: str, rule: str) -> tuple[dict, float]:
    ok, png = cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    if not ok:
        raise RuntimeError("cannot encode the frame as PNG")
    query = urllib.parse.urlencode({"object": name, "rule": rule, "top_k": GRASP_TOP_K, "scale": 1.0})
    req = urllib.request.Request(
        f"{url.rstrip('/')}/grasps?{query}", data=png.tobytes(), method="POST", headers={"Content-Type": "image/png"}
    )
    t0 = time.perf_counter()
    with urllib.request.urlopen(req, timeout=HTTP_TIMEOUT_S) as resp:
        body = json.loads(resp.read())
    return body, (time.perf_counter() - t0) * MS


def _gt_detections(labels, classes: tuple[str, ...]) -> ObjectBoxes:
    tools = [lb for lb in labels if lb.cls is not None]
    return ObjectBoxes(
        np.array([lb.box for lb in tools], float).reshape(-1, 4),
        np.ones(len(tools)),
        np.array([classes.index(lb.cls) for lb in tools], int),
        classes,
    )


def _execute(world, spec, obs, layout, rect) -> list[int]:
    if rect is None:
        return []
    result = execute(world, spec, obs.plan(np.asarray(rect)), None, layout)
    return result.lifted if result.success else []


def _tile(rgb: np.ndarray, box, rect, ok: bool, text: str) -> np.ndarray:
    img = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
    s = SHEET_TILE / img.shape[1]
    img = cv2.resize(img, (SHEET_TILE, SHEET_TILE))
    if box is not None:
        x0, y0, x1, y1 = (int(round(v * s)) for v in box)
        cv2.rectangle(img, (x0, y0), (x1, y1), BOX_BGR, 1)
    if rect is not None:
        c = np.round(to_corners(np.asarray(rect))[0] * s).astype(np.int32)
        cv2.polylines(img, [c], True, RECT_BGR, 1, cv2.LINE_AA)
    cv2.putText(img, text, (3, SHEET_TILE - 5), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1, cv2.LINE_AA)
    return cv2.copyMakeBorder(img, 4, 4, 4, 4, cv2.BORDER_CONSTANT, value=OK_BGR if ok else BAD_BGR)


def run(args: argparse.Namespace) -> dict:
    rng = np.random.default_rng(args.seed)
    detector = OnnxObjectDetector(args.detector)
    classes = detector.classes
    grasp = OnnxModel(args.grasp_model, top_k=GRASP_TOP_K)
    requests: list[Request] = []
    preds, gts, tiles = [], [], []
    with ToolWorld() as world:
        for i in tqdm(range(args.scenes), desc="bench objects", disable=args.quiet):
            spec = make_tool_scene(world, scene_seed("heldout", args.start + i))
            obs, labels = render_tool_scene(world, spec)
            tools = [lb for lb in labels if lb.cls is not None]
            gts.append(
                (
                    np.array([lb.box for lb in tools], float).reshape(-1, 4),
                    np.array([classes.index(lb.cls) for lb in tools], int),
                )
            )
            present = sorted({lb.cls for lb in tools})
            absent = [c for c in classes if c not in present]
            want_absent = bool(absent) and rng.random() < args.absent
            name = absent[int(rng.integers(len(absent)))] if want_absent else present[int(rng.integers(len(present)))]
            # --- the request, timed end to end ---
            t0 = time.perf_counter()
            dets_all = detector.detect(obs.rgb, conf=MAP_CONF)
            t1 = time.perf_counter()
            ranked = grasp.predict(obs.rgb)
            t2 = time.perf_counter()
            kept = dets_all.scores >= detector.info.thresholds()[dets_all.class_ids]  # each class's, as the service
            dets = ObjectBoxes(
                *(a[kept] for a in (dets_all.boxes, dets_all.scores, dets_all.class_ids)),
                classes,
            )
            if args.url:
                body, latency = _service_request(args.url, obs.rgb, name, args.rule)
                found = bool(body["found"])
                g0 = body["grasps"][0] if body.get("grasps") else None
                chosen = [*g0["center"], g0["width"], g0["height"], g0["angle"]] if g0 else None
                box = g0["object"]["box"] if g0 else None
            else:
                q = select_object_grasps(dets, ranked.rects, ranked.scores, name, args.rule, args.shrink)
                latency = (time.perf_counter() - t0) * MS
                found = q.found
                c = q.chosen
                chosen = [float(v) for v in c[0]] if c else None
                box = [float(v) for v in c[2].box] if c else None
            preds.append((dets_all.boxes, dets_all.scores, dets_all.class_ids))
            layout = scene_layout(world, spec) if len(spec.objects) > 1 else None

            def classes_of(lifted: list[int], _spec=spec) -> list[str]:
                return [_spec.class_of(k) or "distractor" for k in lifted]

            lifted = classes_of(_execute(world, spec, obs, layout, chosen)) if not want_absent else []
            baselines = {}
            if not want_absent:
                top = ranked.rects[0] if len(ranked.rects) else None
                baselines["unconditioned"] = classes_of(_execute(world, spec, obs, layout, top))
                oq = select_object_grasps(
                    _gt_detections(labels, classes), ranked.rects, ranked.scores, name, args.rule, args.shrink
                ).chosen
                baselines["oracle-box"] = classes_of(_execute(world, spec, obs, layout, oq[0] if oq else None))
            r = Request(
                i,
                name,
                not want_absent,
                found,
                chosen,
                lifted,
                name in lifted,
                bool(lifted) and name not in lifted,
                latency,
                (t1 - t0) * MS,
                (t2 - t1) * MS,
                baselines,
            )
            requests.append(r)
            ok = (not r.present and not r.found) or r.requested_lifted
            if len(tiles) < SHEET_MAX:
                tiles.append(_tile(obs.rgb, box, chosen, ok, f"{i}: {name}{'' if r.present else ' (absent)'}"))
    det = mean_average_precision(preds, gts, len(classes), 0.5)
    present = [r for r in requests if r.present]
    absent = [r for r in requests if not r.present]
    lat = [r.latency_ms for r in requests]

    def rate(xs) -> float | None:
        xs = list(xs)
        return sum(xs) / len(xs) if xs else None

    summary = {
        "scenes": len(requests),
        "detector": report_path(args.detector),
        "grasp_model": report_path(args.grasp_model),
        "grasp_model_version": grasp.metadata.get("model_version"),
        "mode": "service" if args.url else "local",
        "rule": args.rule,
        "detection": {
            "map50": det["map"],
            "ap50": {c: (None if np.isnan(a) else a) for c, a in zip(classes, det["ap"], strict=True)},
        },
        "present_requests": len(present),
        "requested_pick_rate": rate(r.requested_lifted for r in present),
        "wrong_object_rate": rate(r.wrong_object for r in present),
        "not_found_rate": rate(not r.found for r in present),
        "absent_requests": len(absent),
        "absent_correct_rate": rate(not r.found for r in absent),
        "baselines": {
            name: {
                "requested_pick_rate": rate(r.requested in r.baselines[name] for r in present),
                "wrong_object_rate": rate(
                    bool(r.baselines[name]) and r.requested not in r.baselines[name] for r in present
                ),
            }
            for name in ("unconditioned", "oracle-box")
        },
        "latency_ms": {
            "mean": statistics.fmean(lat),
            "p50": float(np.percentile(lat, 50)),
            "p95": float(np.percentile(lat, 95)),
            "detect_mean": statistics.fmean(r.detect_ms for r in requests),
            "grasp_mean": statistics.fmean(r.grasp_ms for r in requests),
        },
    }
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").write_text(json.dumps({**summary, "requests": [asdict(r) for r in requests]}, indent=1))
    if tiles:
        write_sheet(tiles, out / "sheet.png", SHEET_COLUMNS)
    return summary


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenes", type=int, default=40)
    ap.add_argument("--start", type=int, default=HELDOUT_TOOL_SCENE_START, help="first held-out scene index")
    shipped = manifest.load()
    ap.add_argument("--detector", type=Path, default=shipped.path("objdet"))
    ap.add_argument("--grasp-model", type=Path, default=shipped.path("multi"))
    ap.add_argument("--rule", choices=RULES, default="highest_score")
    ap.add_argument("--shrink", type=float, default=DEFAULT_SHRINK)
    ap.add_argument("--absent", type=float, default=0.2, help="fraction of requests for an absent tool")
    ap.add_argument("--url", default="", help="the running service (default: detector and grasp net in-process)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=REPO / "runs" / "bench-objects")
    ap.add_argument("--quiet", action="store_true")
    summary = run(ap.parse_args(argv))
    print(json.dumps(summary, indent=1))


if __name__ == "__main__":
    main()
