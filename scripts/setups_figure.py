"""What each setup family's cameras see, and what the network is sent: a contact sheet (sim.setups).

Each row is one family; each pair of tiles one scene (three objects, training ids, seeds 0..N-1): the camera's
frame (resized to a tile) and the 224 x 224 network input that frame becomes when scaled by its cell's
calibration (``grasp.framing.frame_to_input``), the nominal camera first.

Usage: python scripts/setups_figure.py --out results/sim/setups.png [--scenes 3]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import numpy as np

from grasp.framing import frame_to_input
from sim.camera import frame_scale
from sim.objects import parse_objects
from sim.randomise import DrawOptions
from sim.scene import World, make_scene
from sim.setups import SETUPS

TILE = 224
LABEL_BGR = (255, 255, 255)
OUTLINE_BGR = (0, 0, 0)
NET_INPUT = 224
OBJECTS_PER_SCENE = 3


def _tile(rgb: np.ndarray, text: str) -> np.ndarray:
    img = cv2.resize(cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), (TILE, TILE), interpolation=cv2.INTER_AREA)
    for colour, thickness in ((OUTLINE_BGR, 3), (LABEL_BGR, 1)):  # outlined: readable on any table
        cv2.putText(img, text, (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4, colour, thickness, cv2.LINE_AA)
    return img


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--scenes", type=int, default=3)
    args = ap.parse_args()
    world, refs = World(), parse_objects("training")
    rows = []
    for family in (None, *SETUPS):
        tiles = []
        for seed in range(args.scenes):
            spec = make_scene(world, seed, refs, OBJECTS_PER_SCENE, options=DrawOptions(setup=family))
            world.build(spec)
            obs = world.render()
            scale = frame_scale(metres_per_pixel=obs.calibration)
            net, _ = frame_to_input(obs.rgb, NET_INPUT, scale)
            c = spec.camera
            tiles += [_tile(obs.rgb, f"{family or 'nominal'}: {c.width} px, {c.distance:.2f} m"),
                      _tile(net, f"to the net x{scale:.2f}")]
        rows.append(np.hstack(tiles))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(args.out), np.vstack(rows))
    print(args.out)


if __name__ == "__main__":
    main()
