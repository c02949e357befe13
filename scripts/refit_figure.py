"""A picture of refitted grasps in the simulated cell: the first validation objects (800-899, in order) whose
picks the pipeline refits, each with the net's first grasp (red, refused) and the grasp acted on instead
(green: turned or fitted; "Refitting refused grasps" in docs/ROBOT.md).  Needs a running service:
``python -m service --models models --grpc-port 50051 &``, then

``python scripts/refit_figure.py --service 127.0.0.1:50051 --out results/robot/refit.png``

Validation objects only: the held-out ones stay out of the pictures that explain a choice.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import numpy as np

from grasp.geometry import to_corners
from robot.backends.dryrun import DryRunBackend
from robot.calibration import load_calibration
from robot.cli import with_frame_scale
from robot.pipeline import FITTED, TURNED, attempt_pick
from robot.selection import SelectionRule, rank_grasps
from robot.settings import RobotSettings
from robot.sources import CallableSource
from robot.streaming import GraspClient
from sim.cell.world import SimWorld
from sim.objects import ID_POOLS

ROOT = Path(__file__).resolve().parents[1]
REFUSED_BGR, ACTED_BGR, TEXT_BGR = (40, 40, 230), (60, 200, 60), (255, 255, 255)
CROP_W, CROP_H, ZOOM = 240, 160, 2  # frame px around the grasp acted on, and their magnification
COLUMNS = 2


def _tile(rgb: np.ndarray, refused: np.ndarray, acted: np.ndarray, text: str) -> np.ndarray:
    """The frame around the grasp acted on, zoomed, with both rectangles (5,) and a caption."""
    img = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
    cv2.polylines(img, [to_corners(refused[None])[0].astype(np.int32)], True, REFUSED_BGR, 1)
    cv2.polylines(img, [to_corners(acted[None])[0].astype(np.int32)], True, ACTED_BGR, 2)
    h, w = img.shape[:2]
    x0 = int(np.clip(acted[0] - CROP_W / 2, 0, w - CROP_W))
    y0 = int(np.clip(acted[1] - CROP_H / 2, 0, h - CROP_H))
    tile = cv2.resize(img[y0 : y0 + CROP_H, x0 : x0 + CROP_W], None, fx=ZOOM, fy=ZOOM, interpolation=cv2.INTER_NEAREST)
    cv2.putText(tile, text, (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.6, TEXT_BGR, 1, cv2.LINE_AA)
    return tile


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--service", default="127.0.0.1:50051")
    ap.add_argument("--config", default=str(ROOT / "robot/configs/sim_fixed_camera.yaml"))
    ap.add_argument("--objects", type=int, nargs="+", help="validation random_urdfs indices (default: all)")
    ap.add_argument("--max", type=int, default=4, help="pictures of this many refitted picks")
    ap.add_argument("--seed", type=int, default=0, help="the world's draws (where and how each object lies)")
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args(argv)
    args.objects = args.objects or list(ID_POOLS["validation"])
    bad = [i for i in args.objects if i not in ID_POOLS["validation"]]
    if bad:
        raise SystemExit(f"objects {bad} are not validation objects ({ID_POOLS['validation']})")
    calib = load_calibration(args.config)
    settings = with_frame_scale(RobotSettings(service=args.service), calib)  # the scale robot pick sends
    world = SimWorld(calib, seed=args.seed)
    tiles = []
    try:
        source = CallableSource(world.render, name="sim-camera")
        with GraspClient(settings.stream_settings()) as client:
            client.wait_ready()
            for index in args.objects:
                world.clear_objects()
                world.spawn_object(index)
                frame = source.read()
                det = client.detect(frame)
                first = rank_grasps(det)[0]
                a = attempt_pick(DryRunBackend(), det, frame, calib, SelectionRule(), True, plan_only=True)
                if not (a.done and a.selected.reason in (TURNED, FITTED)):
                    continue
                text = f"{index}: {a.selected.reason}, {a.pose.opening * 1000:.0f} mm"
                tiles.append(_tile(frame.image, first.rect, a.selected.rect, text))
                print(text)
                if len(tiles) == args.max:
                    break
    finally:
        world.close()
    if not tiles:
        raise SystemExit("no pick of these objects was refitted")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    tiles += [np.zeros_like(tiles[0])] * (-len(tiles) % COLUMNS)
    rows = [np.concatenate(tiles[k : k + COLUMNS], 1) for k in range(0, len(tiles), COLUMNS)]
    cv2.imwrite(str(args.out), np.concatenate(rows, 0))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
