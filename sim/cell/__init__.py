"""The simulated Baxter cell, built on ``sim``: the world (``sim``'s pybullet client, physics constants,
settle loop, camera and render call) with the SDK's Baxter, and the ``robot pick --sim`` runs.

* :mod:`sim.cell.world` -- :class:`SimWorld`: Baxter URDF, table, dropped objects, the calibrated camera;
* :mod:`sim.cell.baxter` -- :class:`SimBaxter`: the ``BaxterBackend`` on it (PyBullet IK, motors);
* :mod:`sim.cell.picks` -- single held-out objects (``robot pick --sim``);
* :mod:`sim.cell.tools` -- fetching a named tool from tool scenes (``--sim --object`` / ``--say``);
* :mod:`sim.cell.trials` -- what both runs share (the timed service, the summary);
* :mod:`sim.cell.fingers` -- a cell's fingers from its calibration, for labels (``sim generate --fingers``);
* :mod:`sim.cell.markers` -- check points rendered for ``check-calibration --sim``.

Each trial goes through the same pick pipeline as the real cell (:mod:`robot.pipeline`).
"""

from sim.cell.baxter import SimBaxter
from sim.cell.world import SimObject, SimWorld

__all__ = ["SimBaxter", "SimObject", "SimWorld"]
