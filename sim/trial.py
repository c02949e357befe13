"""One grasp trial: open, force-guarded descent, close with a force limit, lift, hold, shake.

:func:`execute` rebuilds the world from the scene spec for every trial (so a
saved scene gives identical outcomes) with *physics locality*: only objects
the gripper can reach (within :func:`reach` of the grasp centre) and the
objects touching those are dynamic; the rest are loaded as static bodies.
They still collide, they just cannot be moved.  In 5-object clutter this cuts
the cost of a physics step several times over (docs/SIM.md has the figures
and the agreement with fully dynamic trials).

Success = the target (or, with ``target=None``, any object) ends at least
:data:`LIFT_SUCCESS` above where it started and touches both fingers, after
the lift, the hold and the shake.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from sim.gripper import FINGER_THICKNESS, MAX_OPENING, OPEN_MARGIN, GraspPose
from sim.physics import TIME_STEP
from sim.scene import SceneSpec, World

GUARD_FORCE = 8.0  # N of contact force on the gripper that stops the descent
DESCEND_SPEED = 0.3  # m/s (peak)
LIFT_SPEED = 0.6  # m/s (peak)
LIFT_HEIGHT = 0.18  # m; the issue asks for >= 15 cm
LIFT_SUCCESS = 0.12  # m the target must rise
MIN_CLOSE_TIME = 0.1  # s
MAX_CLOSE_TIME = 0.35  # s
CLOSE_CHECK_EVERY = 6  # steps
CLOSE_STILL = 0.0002  # m of gap change per check that counts as "fingers stopped"
HOLD_TIME = 0.1  # s, after the lift and after the shake
SHAKE_AMPLITUDE = 0.02  # m
SHAKE_FREQUENCY = 2.5  # Hz
SHAKE_CYCLES = 1.0
LOCALITY_MARGIN = 0.01  # m beyond the fingers' sweep that still counts as reachable
QUINTIC_PEAK = 1.875  # peak speed of the quintic profile = QUINTIC_PEAK * distance / duration


@dataclass
class TrialResult:
    """Outcome of one executed grasp.

    ``reason``: ``success``, ``missed`` (target not between the fingers after
    closing), ``slipped`` (lost while lifting), ``dropped`` (lost while holding
    or shaking) or ``no_target``.  ``lifted`` lists scene object indices that
    ended lifted and held; ``descent_contact`` whether the gripper touched an
    object on the way down.
    """

    success: bool
    reason: str
    target: int | None
    lifted: list[int] = field(default_factory=list)
    descent_contact: bool = False
    too_wide: bool = False
    steps: int = 0

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class SceneLayout:
    """Resting layout used for locality: per object xy bounds (min x, min y, max x, max y) and neighbours."""

    bounds: dict[int, tuple[float, float, float, float]]
    neighbours: dict[int, frozenset[int]]


def scene_layout(world: World, spec: SceneSpec) -> SceneLayout:
    """Build ``spec`` (all dynamic) and read each object's bounds and the objects it touches."""
    world.build(spec, textures=False)
    p = world.p
    p.performCollisionDetection()
    by_uid = {uid: i for i, uid in world.object_uids.items()}
    bounds, neighbours = {}, {}
    for i, uid in world.object_uids.items():
        lo, hi = p.getAABB(uid)
        bounds[i] = (lo[0], lo[1], hi[0], hi[1])
        touching = {by_uid[c[2]] for c in p.getContactPoints(bodyA=uid) if c[2] in by_uid and c[2] != uid}
        neighbours[i] = frozenset(touching)
    return SceneLayout(bounds, neighbours)


def reach(pose: GraspPose) -> float:
    """Distance (m) from the grasp centre within which the fingers (and the shake) can touch an object."""
    return pose.opening / 2 + FINGER_THICKNESS + SHAKE_AMPLITUDE + LOCALITY_MARGIN


def active_objects(layout: SceneLayout, pose: GraspPose) -> set[int]:
    """Objects within reach of the grasp, plus the objects touching them."""
    x, y, _ = pose.position
    r = reach(pose)
    near = set()
    for i, (x0, y0, x1, y1) in layout.bounds.items():
        dx = max(x0 - x, 0.0, x - x1)
        dy = max(y0 - y, 0.0, y - y1)
        if np.hypot(dx, dy) <= r:
            near.add(i)
    return near.union(*(layout.neighbours[i] for i in near)) if near else near


def execute(
    world: World,
    spec: SceneSpec,
    pose: GraspPose,
    target: int | None,
    layout: SceneLayout | None = None,
    locality: bool = True,
) -> TrialResult:
    """Rebuild ``spec`` in ``world`` and run one trial of ``pose`` on ``target`` (None: any object)."""
    fixed: set[int] = set()
    if locality and len(spec.objects) > 1:
        layout = layout or scene_layout(world, spec)
        active = active_objects(layout, pose) | ({target} if target is not None else set())
        fixed = set(spec.object_indices) - active
    world.build(spec, textures=False, fixed=fixed)
    return run_trial(world, pose, target)


def _steps(seconds: float) -> int:
    return max(1, int(round(seconds / TIME_STEP)))


def _smooth(s: float) -> float:
    """Quintic 0 -> 1 profile with zero velocity and acceleration at both ends."""
    return s * s * s * (10 - 15 * s + 6 * s * s)


class _Run:
    """Stepping helpers for one trial (counts steps; moves follow smooth profiles)."""

    def __init__(self, world: World, pose: GraspPose) -> None:
        assert world.gripper is not None
        self.p, self.g, self.world = world.p, world.gripper, world
        self.x, self.y, _ = pose.position
        self.yaw = pose.yaw
        self.steps = 0

    def step(self, n: int = 1) -> None:
        for _ in range(n):
            self.p.stepSimulation()
        self.steps += n

    def hold(self, z: float, dx: float = 0.0, dy: float = 0.0) -> None:
        self.g.hold((self.x + dx, self.y + dy, z), self.yaw)

    def move_z(self, z0: float, z1: float, speed: float, guard: bool = False) -> tuple[float, bool]:
        """Move the fingertips from height z0 to z1; with ``guard``, stop when the gripper presses on a thing.

        Returns the height reached and whether anything but the table touched the gripper on the way.
        """
        n = _steps(max(QUINTIC_PEAK * abs(z1 - z0) / speed, TIME_STEP))
        touched = False
        for k in range(1, n + 1):
            self.hold(z0 + (z1 - z0) * _smooth(k / n))
            self.step()
            if guard:
                force = self.g.contact_force(exclude=self.world.table_uid)
                touched = touched or force > 0
                if force > GUARD_FORCE:
                    z = self.g.tip_height()
                    self.hold(z)
                    return z, touched
        return z1, touched

    def close(self, gap: float) -> None:
        """Close the fingers towards ``gap`` (m; force-limited) until they stop moving."""
        self.g.set_fingers(gap)
        start = self.steps
        self.step(_steps(MIN_CLOSE_TIME))
        gap = self.g.gap()
        while (self.steps - start) * TIME_STEP < MAX_CLOSE_TIME:
            self.step(CLOSE_CHECK_EVERY)
            new = self.g.gap()
            if abs(new - gap) < CLOSE_STILL:
                break
            gap = new

    def shake(self, z: float) -> None:
        """A horizontal figure-of-eight in the gripper's frame, faded in and out (smooth start and stop)."""
        c, s = np.cos(self.yaw), np.sin(self.yaw)
        n = _steps(SHAKE_CYCLES / SHAKE_FREQUENCY)
        for k in range(1, n + 1):
            t = k * TIME_STEP
            env = np.sin(np.pi * k / n) ** 2
            a = env * SHAKE_AMPLITUDE * np.sin(2 * np.pi * SHAKE_FREQUENCY * t)
            b = env * SHAKE_AMPLITUDE * np.sin(4 * np.pi * SHAKE_FREQUENCY * t) / 2
            self.hold(z, a * c - b * s, a * s + b * c)
            self.step()
        self.hold(z)


def run_trial(world: World, pose: GraspPose, target: int | None) -> TrialResult:
    """Execute one grasp in ``world`` (freshly built, gripper parked) on scene object ``target``.

    Stops early once the outcome is decided (nothing between the fingers, or
    nothing lifted).  ``target=None`` accepts any lifted object.
    """
    p, g = world.p, world.gripper
    assert g is not None
    uids = world.object_uids
    if target is not None and target not in uids:
        return TrialResult(False, "no_target", target)
    start_z = {i: p.getBasePositionAndOrientation(b)[0][2] for i, b in uids.items()}
    x, y, tip_z = pose.position
    too_wide = pose.width + OPEN_MARGIN > MAX_OPENING
    z0 = max(pose.approach_z, tip_z)
    g.teleport((x, y, z0), pose.yaw, pose.opening)
    run = _Run(world, pose)
    candidates = [target] if target is not None else list(uids)

    def held(i: int) -> bool:
        left, right = g.touching(uids[i])
        return left and right

    def lifted(i: int) -> bool:
        return p.getBasePositionAndOrientation(uids[i])[0][2] - start_z[i] >= LIFT_SUCCESS and held(i)

    def result(reason: str, final: list[int]) -> TrialResult:
        all_lifted = [i for i in uids if lifted(i)] if final else []
        return TrialResult(bool(final), reason, target, all_lifted, descent, too_wide, run.steps)

    # 1. force-guarded descent; 2. close with a force limit
    z, descent = run.move_z(z0, tip_z, DESCEND_SPEED, guard=True)
    run.close(pose.closed_gap)
    if not [i for i in candidates if held(i)]:
        return result("missed", [])
    # 3. lift and hold
    z_top = z + LIFT_HEIGHT
    run.move_z(z, z_top, LIFT_SPEED)
    run.step(_steps(HOLD_TIME))
    if not [i for i in candidates if lifted(i)]:
        return result("slipped", [])
    # 4. shake and hold
    run.shake(z_top)
    run.step(_steps(HOLD_TIME))
    final = [i for i in candidates if lifted(i)]
    return result("success" if final else "dropped", final)
