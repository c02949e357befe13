"""``robot pick --sim --object NAME``: the simulated Baxter fetches a named tool from a cluttered table.

Scenes are the held-out tool scenes of :mod:`sim.tool_scenes` (``scene_seed("heldout", i)`` from index
``start``, 100000 by default as in ``loadtest/bench_objects.py``, beyond any dataset written for
training): 1-4 procedural tools and 0-3 ``random_urdfs`` distractors (ids 000-899, the only ones tool
scenes allow), drawn and settled by :func:`sim.tool_scenes.make_tool_scene` in a ``sim`` world, then
rebuilt at the same poses on the robot cell's table (shifted to its centre), settled again and cut to the
objects the cell's camera sees whole.

Each trial asks for the tool ``wanted``: a scene where it is in view, or (a fraction ``absent`` of the
trials) a scene without one.  The camera frame goes to the service with ``Frame.object = wanted``; not
found -> a warning and no motion; otherwise the service's first grasp (its rule's choice on the most
confident instance) -> pose -> safety checks -> IK -> hover, descend, close, lift, hand-over pose, where
what the gripper holds is recorded -> release.

Outcomes per trial: ``delivered`` (the requested tool was held at the hand-over pose), ``wrong_object``
(something else was, not the requested tool), ``nothing`` (nothing held; ``stage`` says why),
``not_found`` (the service found no such tool: warning, nothing moved), ``service_error``.
"""

from __future__ import annotations

import functools
import inspect
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pybullet as pb

from robot.calibration import Calibration, TransformSpec
from robot.detections import Detections
from robot.selection import SelectionRule, select_grasp
from robot.sim_run import PickFailed, attempt_pick
from robot.simulation import SimBaxter, SimObject, SimWorld, _stdout_to_stderr
from robot.sources import CallableSource
from robot.streaming import ServiceUnavailable
from sim.defaults import ABSENT_TOOL_FRACTION, HELDOUT_TOOL_SCENE_START

__all__ = ["ToolRunConfig", "PlacedObject", "UnknownSimTool", "place_tool_scene", "run_tool_picks"]

LOG = logging.getLogger(__name__)
MAX_SCENES_PER_TRIAL = 60  # scenes looked at for one trial before giving up
LIFT_SUCCESS_FRACTION = 0.5  # held = raised by at least half the lift height
VIEW_MARGIN_PX = 4  # objects touching this border band are cut by the image edge
MIN_VISIBLE_PIXELS = 150  # ~0.4 cm^2 at the cell camera's 0.5 mm per pixel
SETTLE_MAX_STEPS = 720  # 3 s of simulated time
SETTLE_CHECK_EVERY = 12
SETTLE_LINEAR = 0.005  # m/s
SETTLE_ANGULAR = 0.05  # rad/s
GRIPPER_DOWN = (0.0, 1.0, 0.0, 0.0)
# Beside the table, out of the fixed camera's view, reachable by the left arm gripper-down.
SIM_HANDOVER = TransformSpec(translation=(0.60, 0.62, 0.05), quaternion=GRIPPER_DOWN)
MS_PER_S = 1000.0
DELIVERED, WRONG_OBJECT, NOTHING, NOT_FOUND, SERVICE_ERROR = (
    "delivered",
    "wrong_object",
    "nothing",
    "not_found",
    "service_error",
)


class UnknownSimTool(ValueError):
    """The requested tool is not one the simulation can build."""


@dataclass(frozen=True)
class ToolRunConfig:
    """``wanted`` tool class; ``trials``; held-out scenes from ``start``; ``absent`` fraction of trials."""

    wanted: str
    trials: int = 20
    seed: int = 0
    start: int = HELDOUT_TOOL_SCENE_START
    absent: float = ABSENT_TOOL_FRACTION
    use_depth: bool = True


@dataclass
class PlacedObject:
    """An object on the cell's table: its body, tool class (``None``: distractor), name, resting height."""

    body: int
    cls: str | None
    name: str
    rest_z: float = 0.0


class _Client:
    """``sim.tools.build_tool`` wants a ``BulletClient``: pybullet's functions bound to the cell's client."""

    def __init__(self, client: int) -> None:
        self._client = client

    def __getattr__(self, name: str):
        attr = getattr(pb, name)
        if inspect.isbuiltin(attr):
            return functools.partial(attr, physicsClientId=self._client)
        return attr


def _build(world: SimWorld, spec) -> list[PlacedObject]:
    """Create the scene's objects on the cell's table (poses shifted from the sim table to the cell's)."""
    from sim.scene import load_object
    from sim.spec import TABLE_Z
    from sim.tool_scenes import is_tool
    from sim.tools import build_tool

    client = _Client(world.client)
    centre = world.table_centre()
    offset = np.array([centre[0], centre[1], world.table_top - TABLE_Z])
    placed = []
    for o in spec.objects:
        pos = (np.asarray(o.position) + offset).tolist()
        if is_tool(o):
            shape = spec.tools[o.key]
            uid = build_tool(client, shape, pos, o.orientation, o.mass, o.friction)
            placed.append(PlacedObject(uid, shape.cls, f"tool:{shape.cls}"))
            continue
        uid = load_object(client, o, pos)
        placed.append(PlacedObject(uid, None, f"random_urdfs/{o.key}"))
    return placed


def _settle(world: SimWorld, placed: list[PlacedObject]) -> None:
    for _ in range(0, SETTLE_MAX_STEPS, SETTLE_CHECK_EVERY):
        world.step(SETTLE_CHECK_EVERY)
        if all(_at_rest(world, o.body) for o in placed):
            return


def _at_rest(world: SimWorld, body: int) -> bool:
    lin, ang = pb.getBaseVelocity(body, physicsClientId=world.client)
    return bool(np.linalg.norm(lin) < SETTLE_LINEAR and np.linalg.norm(ang) < SETTLE_ANGULAR)


def _z(world: SimWorld, body: int) -> float:
    return float(pb.getBasePositionAndOrientation(body, physicsClientId=world.client)[0][2])


def place_tool_scene(world: SimWorld, spec) -> list[PlacedObject]:
    """Rebuild a settled tool scene (:class:`sim.tool_scenes.ToolSceneSpec`) on the cell's table.

    Settles it, removes what the camera does not see whole (or what fell off the table), settles again;
    the kept objects are registered in ``world.objects`` (so ``clear_objects`` removes them).
    """
    placed = _build(world, spec)
    _settle(world, placed)
    seg = world.segmentation()
    border = np.ones(seg.shape, dtype=bool)
    border[VIEW_MARGIN_PX:-VIEW_MARGIN_PX, VIEW_MARGIN_PX:-VIEW_MARGIN_PX] = False
    cut = set(np.unique(seg[border]).tolist())
    keep = []
    for o in placed:
        visible = int(np.count_nonzero(seg == o.body))
        if visible >= MIN_VISIBLE_PIXELS and o.body not in cut and _z(world, o.body) > world.table_top:
            keep.append(o)
        else:
            pb.removeBody(o.body, physicsClientId=world.client)
    if len(keep) < len(placed):
        _settle(world, keep)
    for o in keep:
        o.rest_z = _z(world, o.body)
        world.objects.append(SimObject(o.body, -1, o.rest_z))
    return keep


def _held(world: SimWorld, placed: list[PlacedObject], lift_height: float) -> list[PlacedObject]:
    return [o for o in placed if _z(world, o.body) - o.rest_z > LIFT_SUCCESS_FRACTION * lift_height]


def _with_handover(calib: Calibration) -> Calibration:
    """The calibration with a hand-over pose (the cell's, else :data:`SIM_HANDOVER`)."""
    if calib.pick.handover is not None:
        return calib
    return calib.model_copy(update={"pick": calib.pick.model_copy(update={"handover": SIM_HANDOVER})})


def _scene_for(tool_world, world: SimWorld, wanted: str, present: bool, first: int) -> tuple[int, list]:
    """The first held-out scene from index ``first`` with ``wanted`` in view (``present``) or absent."""
    from sim.tool_scenes import is_tool, make_tool_scene, scene_seed

    for j in range(first, first + MAX_SCENES_PER_TRIAL):
        spec = make_tool_scene(tool_world, scene_seed("heldout", j))
        classes = {spec.tools[o.key].cls for o in spec.objects if is_tool(o)}
        if (wanted in classes) != present:
            continue
        world.clear_objects()
        placed = place_tool_scene(world, spec)
        in_view = {o.cls for o in placed if o.cls}
        if in_view and (wanted in in_view) == present:
            return j, placed
    world.clear_objects()
    raise RuntimeError(
        f"no held-out scene from {first} to {first + MAX_SCENES_PER_TRIAL - 1} "
        f"{'with' if present else 'without'} a {wanted} in view"
    )


def _summary(records: list[dict], cfg: ToolRunConfig, model: tuple[str, str], service_ms: list[float]) -> dict:
    present = [r for r in records if r["present"]]
    absent = [r for r in records if not r["present"]]

    def rate(rs: list[dict], outcome: str) -> float | None:
        return round(sum(r["outcome"] == outcome for r in rs) / len(rs), 4) if rs else None

    outcomes: dict[str, int] = {}
    for r in records:
        outcomes[r["outcome"]] = outcomes.get(r["outcome"], 0) + 1
    return {
        "object": cfg.wanted,
        "trials": len(records),
        "present_trials": len(present),
        "delivered": sum(r["outcome"] == DELIVERED for r in present),
        "delivered_rate": rate(present, DELIVERED),
        "wrong_object_rate": rate(present, WRONG_OBJECT),
        "nothing_rate": rate(present, NOTHING),
        "not_found_rate": rate(present, NOT_FOUND),
        "absent_trials": len(absent),
        "absent_warned_rate": rate(absent, NOT_FOUND),
        "absent_moved": sum(r["moved"] for r in absent),
        "outcomes": outcomes,
        "scenes": f"sim.tool_scenes heldout {cfg.start}+ (distractors random_urdfs 000-899)",
        "model": model[0],
        "model_version": model[1],
        "depth": cfg.use_depth,
        "seed": cfg.seed,
        "service_ms_mean": round(float(np.mean(service_ms)), 1) if service_ms else None,
        "trial_s_mean": round(float(np.mean([r["seconds"] for r in records])), 2) if records else None,
        "records": records,
    }


def run_tool_picks(
    calib: Calibration,
    detect,
    cfg: ToolRunConfig,
    rule: SelectionRule | None = None,
    warn: Callable[[str], None] | None = None,
) -> dict:
    """Run ``cfg.trials`` "fetch the ``cfg.wanted``" trials; ``detect(CapturedFrame) -> Detections`` is the
    service asked for that object; ``warn(text)`` shows the operator a not-found warning (default: logged).
    Returns a JSON-able summary with per-trial records."""
    warn = warn or LOG.warning
    from sim.tool_scenes import ToolWorld
    from sim.tools import TOOL_CLASSES

    if cfg.wanted not in TOOL_CLASSES:
        raise UnknownSimTool(f"the simulation has no {cfg.wanted!r}; it builds {', '.join(TOOL_CLASSES)}")
    rule = rule or SelectionRule(mode="first", label=cfg.wanted)
    calib = _with_handover(calib)
    rng = np.random.default_rng(cfg.seed)
    world = SimWorld(calib, seed=cfg.seed)
    with _stdout_to_stderr():  # pybullet's C code prints on stdout: keep it for the JSON report
        tool_world = ToolWorld()
    try:
        robot = SimBaxter(world, calib.pick.limb)
        robot.enable()
        source = CallableSource(world.render, name="sim-camera")
        records: list[dict] = []
        service_ms: list[float] = []
        model = ("", "")
        next_scene = cfg.start
        for i in range(cfg.trials):
            t0 = time.monotonic()
            present = not bool(rng.random() < cfg.absent)
            robot.go_home()
            with _stdout_to_stderr():
                index, placed = _scene_for(tool_world, world, cfg.wanted, present, next_scene)
            next_scene = index + 1
            frame = source.read()
            motions = robot.motions
            rec: dict = {
                "trial": i,
                "scene": index,
                "requested": cfg.wanted,
                "present": present,
                "on_table": [o.cls or o.name for o in placed],
                "lifted": [],
            }
            ts = time.monotonic()
            try:
                det: Detections = detect(frame)
            except ServiceUnavailable as e:  # one failed request does not end the run
                rec.update(outcome=SERVICE_ERROR, reason=str(e), moved=False, seconds=round(time.monotonic() - t0, 2))
                records.append(rec)
                continue
            service_ms.append((time.monotonic() - ts) * MS_PER_S)
            model = (det.model, det.model_version)
            rec["found"] = det.found
            rec["detected"] = [{"class": o.label, "score": round(o.score, 3)} for o in det.objects]
            rec["rule"] = det.rule
            if not det.found:
                rec["outcome"], rec["warning"] = NOT_FOUND, f"no {cfg.wanted} on the table"
                warn(f"trial {i}: {rec['warning']} (the service did not detect one); not moving")
            else:
                rec.update(_attempt(world, robot, calib, det, frame, rule, cfg, placed))
            rec["moved"] = robot.motions != motions
            rec["seconds"] = round(time.monotonic() - t0, 2)
            LOG.info("trial %d: %s", i, rec)
            records.append(rec)
        return _summary(records, cfg, model, service_ms)
    finally:
        tool_world.close()
        world.close()


def _attempt(
    world: SimWorld,
    robot: SimBaxter,
    calib: Calibration,
    det: Detections,
    frame,
    rule: SelectionRule,
    cfg: ToolRunConfig,
    placed: list[PlacedObject],
) -> dict:
    """Select, plan and execute one pick; what was held at the hand-over pose decides the outcome."""
    lift = calib.pick.lift_height
    out: dict = {}
    sel = select_grasp(det, rule)
    if sel is None:
        return {"outcome": NOTHING, "stage": "no_grasp"}
    out["score"] = round(sel.score, 4)
    held: list[PlacedObject] = []
    at_lift: list[PlacedObject] = []

    def look(step: str) -> None:
        if step == "lift":
            at_lift.extend(_held(world, placed, lift))
        elif step == "handover":
            held.extend(_held(world, placed, lift))

    try:
        report = attempt_pick(robot, world, calib, frame, det, sel, cfg.use_depth, out, on_step=look)
        stage = "dropped" if report.holding else "missed"
    except PickFailed as e:
        stage, out["reason"] = e.stage, str(e)
        if not held:
            held.extend(_held(world, placed, lift))
    names = [o.cls or o.name for o in held]
    out["lifted"] = names
    out["held_at_lift"] = [o.cls or o.name for o in at_lift]
    if cfg.wanted in names:
        out["outcome"] = DELIVERED
    elif names:
        out["outcome"] = WRONG_OBJECT
    else:
        out["outcome"], out["stage"] = NOTHING, stage
    return out
