"""``robot check-calibration --sim``: the check points as the simulated camera sees them."""

from __future__ import annotations

import numpy as np
import pybullet as pb

from robot.calibration import Calibration
from sim.cell.baxter import SimBaxter
from sim.cell.world import SimWorld

__all__ = ["marker_pixels"]

MARKER_RADIUS_M = 0.004
MARKER_RGBA = (1.0, 0.0, 0.0, 1.0)


def marker_pixels(calib: Calibration) -> np.ndarray:
    """Render a red marker at each check point in the simulated cell; their pixel centroids (N, 2), NaN if unseen."""
    world = SimWorld(calib)
    try:
        SimBaxter(world, calib.pick.limb)  # the arm at home, out of the fixed camera's view
        out = []
        for cp in calib.check_points:
            vis = world.p.createVisualShape(pb.GEOM_SPHERE, radius=MARKER_RADIUS_M, rgbaColor=MARKER_RGBA)
            body = world.p.createMultiBody(0, -1, vis, list(cp.base))
            rgb, _, _ = world.render()
            world.p.removeBody(body)
            mask = (rgb[:, :, 0] > 200) & (rgb[:, :, 1] < 60) & (rgb[:, :, 2] < 60)
            ys, xs = np.nonzero(mask)
            out.append([xs.mean(), ys.mean()] if len(xs) else [np.nan, np.nan])
        return np.array(out)
    finally:
        world.close()
