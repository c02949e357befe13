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

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from robot.calibration import Calibration, TransformSpec
from robot.detections import GraspCandidates
from robot.pipeline import NO_GRASP, PickAttempt
from robot.selection import SelectionRule, object_request_rule
from robot.sources import CallableSource, CapturedFrame
from robot.streaming import ServiceUnavailable
from sim.cell.baxter import SimBaxter
from sim.cell.trials import (
    LIFT_SUCCESS_FRACTION,
    RunConfig,
    TimedService,
    count_outcomes,
    grasp_record,
    picks_until_held,
    retry_looks,
    run_summary,
)
from sim.cell.world import SimObject, SimWorld, stdout_to_stderr
from sim.defaults import ABSENT_TOOL_FRACTION, HELDOUT_TOOL_SCENE_START
from sim.scene import VIEW_MARGIN_PX

__all__ = ["ToolRunConfig", "PlacedObject", "UnknownSimTool", "place_tool_scene", "run_tool_picks"]

LOG = logging.getLogger(__name__)
MAX_SCENES_PER_TRIAL = 60  # scenes looked at for one trial before giving up
CELL_MIN_VISIBLE_PIXELS = 150  # ~0.4 cm^2 at the cell camera's 0.5 mm per pixel (sim's 224^2 views: 30)
SETTLE_TIME_S = 3.0  # simulated time a rebuilt scene may take to come to rest (sim.scene.settle)
GRIPPER_DOWN = (0.0, 1.0, 0.0, 0.0)
# Beside the table, out of the fixed camera's view, reachable by the left arm gripper-down.
SIM_HANDOVER = TransformSpec(translation=(0.60, 0.62, 0.05), quaternion=GRIPPER_DOWN)
DELIVERED, WRONG_OBJECT, NOTHING, NOT_FOUND, SERVICE_ERROR = (
    "delivered",
    "wrong_object",
    "nothing",
    "not_found",
    "service_error",
)


class UnknownSimTool(ValueError):
    """The requested tool is not one the simulation can build."""


@dataclass(frozen=True, kw_only=True)
class ToolRunConfig(RunConfig):
    """``wanted`` tool class; held-out scenes from ``start``; ``absent`` fraction of trials."""

    wanted: str
    start: int = HELDOUT_TOOL_SCENE_START
    absent: float = ABSENT_TOOL_FRACTION


@dataclass
class PlacedObject:
    """An object on the cell's table: its body, tool class (``None``: distractor), name, resting height."""

    body: int
    cls: str | None
    name: str
    rest_z: float = 0.0


def _build(world: SimWorld, spec, shift: tuple[float, float] = (0.0, 0.0)) -> list[PlacedObject]:
    """Create the scene's objects on the cell's table (poses shifted from the sim table to the cell's, then by
    ``shift`` (x, y) m)."""
    from sim.scene import load_object
    from sim.spec import TABLE_Z
    from sim.tool_scenes import is_tool
    from sim.tools import build_tool

    client = world.p
    centre = world.table_centre()
    offset = np.array([centre[0] + shift[0], centre[1] + shift[1], world.table_top - TABLE_Z])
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


def place_tool_scene(
    world: SimWorld, spec, shift: tuple[float, float] = (0.0, 0.0), keep_cut: bool = False
) -> list[PlacedObject]:
    """Rebuild a settled tool scene (:class:`sim.tool_scenes.ToolSceneSpec`) on the cell's table.

    Settles it, removes what the camera does not see whole (``keep_cut``: only what it does not see at all)
    or what fell off the table, settles again; the kept objects are registered in ``world.objects`` (so
    ``clear_objects`` removes them). ``shift`` (x, y) m moves the whole scene from the table's centre.
    """
    placed = _build(world, spec, shift)
    world.settle([o.body for o in placed], SETTLE_TIME_S)
    seg = world.segmentation()
    border = np.ones(seg.shape, dtype=bool)
    border[VIEW_MARGIN_PX:-VIEW_MARGIN_PX, VIEW_MARGIN_PX:-VIEW_MARGIN_PX] = False
    cut = set() if keep_cut else set(np.unique(seg[border]).tolist())
    keep = []
    for o in placed:
        visible = int(np.count_nonzero(seg == o.body))
        if visible >= CELL_MIN_VISIBLE_PIXELS and o.body not in cut and world.base_z(o.body) > world.table_top:
            keep.append(o)
        else:
            world.p.removeBody(o.body)
    if len(keep) < len(placed):
        world.settle([o.body for o in keep], SETTLE_TIME_S)
    for o in keep:
        o.rest_z = world.base_z(o.body)
        world.objects.append(SimObject(o.body, -1, o.rest_z))
    return keep


def _held(world: SimWorld, placed: list[PlacedObject], lift_height: float) -> list[PlacedObject]:
    return [o for o in placed if world.base_z(o.body) - o.rest_z > LIFT_SUCCESS_FRACTION * lift_height]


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


def _summary(records: list[dict], cfg: ToolRunConfig, service: TimedService, calib: Calibration) -> dict:
    present = [r for r in records if r["present"]]
    absent = [r for r in records if not r["present"]]

    def rate(rs: list[dict], outcome: str) -> float | None:
        return round(sum(r["outcome"] == outcome for r in rs) / len(rs), 4) if rs else None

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
        "first_attempt_delivered": sum(r.get("first_outcome") == DELIVERED for r in present),
        "outcomes": count_outcomes(records),
        "scenes": f"sim.tool_scenes heldout {cfg.start}+ (distractors random_urdfs 000-899)",
        **run_summary(records, service, cfg, calib),
    }


def _found(
    det: GraspCandidates, frame: CapturedFrame, source: CallableSource, service: TimedService
) -> Callable[[], tuple[GraspCandidates, CapturedFrame] | None]:
    """The trial's answer, then per retry a fresh frame's answer while the service still finds the tool."""
    look = retry_looks(det, frame, source, service)

    def found() -> tuple[GraspCandidates, CapturedFrame] | None:
        seen = look()
        return seen if seen is not None and seen[0].found else None

    return found


def run_tool_picks(
    calib: Calibration,
    detect: Callable[[CapturedFrame], GraspCandidates],
    cfg: ToolRunConfig,
    rule: SelectionRule | None = None,
    warn: Callable[[str], None] | None = None,
) -> dict:
    """Run ``cfg.trials`` "fetch the ``cfg.wanted``" trials; ``detect(CapturedFrame) -> GraspCandidates`` is the
    service asked for that object; ``rule`` the robot's selection (default: :func:`object_request_rule`'s);
    ``warn(text)`` shows the operator a not-found warning (default: logged).
    Returns a JSON-able summary with per-trial records."""
    warn = warn or LOG.warning
    from sim.tool_scenes import ToolWorld
    from sim.tools import TOOL_CLASSES

    if cfg.wanted not in TOOL_CLASSES:
        raise UnknownSimTool(f"the simulation has no {cfg.wanted!r}; it builds {', '.join(TOOL_CLASSES)}")
    rule = rule or object_request_rule(SelectionRule(), cfg.wanted)
    calib = _with_handover(calib)
    rng = np.random.default_rng(cfg.seed)
    service = TimedService(detect)
    world = SimWorld(calib, seed=cfg.seed)
    with stdout_to_stderr():  # pybullet's C code prints on stdout: keep it for the JSON report
        tool_world = ToolWorld()
    try:
        robot = SimBaxter(world, calib.pick.limb)
        robot.enable()
        source = CallableSource(world.render, name="sim-camera")
        records: list[dict] = []
        next_scene = cfg.start
        for i in range(cfg.trials):
            t0 = time.monotonic()
            present = not bool(rng.random() < cfg.absent)
            robot.go_home()
            with stdout_to_stderr():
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
            try:
                det = service(frame)
            except ServiceUnavailable as e:  # one failed request does not end the run
                rec.update(outcome=SERVICE_ERROR, reason=str(e), moved=False, seconds=round(time.monotonic() - t0, 2))
                records.append(rec)
                continue
            rec["found"] = det.found
            rec["detected"] = [{"class": o.label, "score": round(o.score, 3)} for o in det.objects]
            rec["rule"] = det.rule
            if not det.found:
                rec["outcome"], rec["warning"] = NOT_FOUND, f"no {cfg.wanted} on the table"
                warn(f"trial {i}: {rec['warning']} (the service did not detect one); not moving")
            else:
                rec.update(_fetch(world, robot, calib, _found(det, frame, source, service), rule, cfg, placed))
            rec["moved"] = robot.motions != motions
            rec["seconds"] = round(time.monotonic() - t0, 2)
            LOG.info("trial %d: %s", i, rec)
            records.append(rec)
        return _summary(records, cfg, service, calib)
    finally:
        tool_world.close()
        world.close()


def _fetch(
    world: SimWorld,
    robot: SimBaxter,
    calib: Calibration,
    look: Callable[[], tuple[GraspCandidates, CapturedFrame] | None],
    rule: SelectionRule,
    cfg: ToolRunConfig,
    placed: list[PlacedObject],
) -> dict:
    """Picks through the pipeline (up to ``pick.attempts``); what was held at the hand-over pose decides the outcome."""
    lift = calib.pick.lift_height
    held: list[PlacedObject] = []
    at_lift: list[PlacedObject] = []

    def watch(step: str) -> None:
        if step == "lift":
            at_lift.extend(_held(world, placed, lift))
        elif step == "handover":
            held.extend(_held(world, placed, lift))

    def judge(attempt: PickAttempt) -> dict:
        out = _fetch_outcome(attempt, world, placed, held, at_lift, cfg.wanted, lift)
        held.clear()
        at_lift.clear()
        return out

    return picks_until_held(robot, look, calib, rule, cfg.use_depth, judge, on_step=watch)


def _fetch_outcome(
    attempt: PickAttempt,
    world: SimWorld,
    placed: list[PlacedObject],
    held: list[PlacedObject],
    at_lift: list[PlacedObject],
    wanted: str,
    lift: float,
) -> dict:
    """One attempt's record: delivered, the wrong object, or nothing (``stage`` says where it stopped)."""
    if attempt.stage == NO_GRASP:
        return {"outcome": NOTHING, "stage": NO_GRASP}
    out = _attempt_record(attempt)
    if attempt.done:
        stage = "dropped" if attempt.report is not None and attempt.report.holding else "missed"
    else:
        stage = attempt.stage
        if not held:
            held = _held(world, placed, lift)
    names = [o.cls or o.name for o in held]
    out["lifted"] = names
    out["held_at_lift"] = [o.cls or o.name for o in at_lift]
    if wanted in names:
        out["outcome"] = DELIVERED
    elif names:
        out["outcome"] = WRONG_OBJECT
    else:
        out["outcome"], out["stage"] = NOTHING, stage
    return out


def _attempt_record(attempt: PickAttempt) -> dict:
    """The chosen grasp's score, the pose's opening and why the attempt stopped, as recorded."""
    out = grasp_record(attempt)
    if not attempt.done:
        out["reason"] = attempt.reason
    return out
