"""The simulated Baxter cell, built on ``sim``: the world (``sim``'s pybullet client, physics constants,
settle loop, camera and render call) with the SDK's Baxter, and the ``robot pick --sim`` runs.

* :mod:`robot.simulated.world` -- :class:`SimWorld`: Baxter URDF, table, dropped objects, the calibrated camera;
* :mod:`robot.simulated.baxter` -- :class:`SimBaxter`: the ``BaxterBackend`` on it (PyBullet IK, motors);
* :mod:`robot.simulated.picks` -- single held-out objects (``robot pick --sim``);
* :mod:`robot.simulated.tools` -- fetching a named tool from tool scenes (``--sim --object`` / ``--say``);
* :mod:`robot.simulated.trials` -- what both runs share (the timed service, the summary);
* :mod:`robot.simulated.markers` -- check points rendered for ``check-calibration --sim``.

Each trial goes through the same pick pipeline as the real cell (:mod:`robot.pipeline`).
"""

from robot.simulated.baxter import SimBaxter
from robot.simulated.world import SimObject, SimWorld

__all__ = ["SimBaxter", "SimObject", "SimWorld"]
