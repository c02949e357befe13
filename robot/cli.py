"""``robot``: the robot client's command line.

* ``robot pick``   -- one frame -> one pick (``--sim``: the whole loop in PyBullet, many trials, in the simulated
  cell :mod:`sim.cell`, imported only then: PyBullet is the ``sim`` extra's, never the robot client's);
* ``robot run``    -- continuous: a ``DetectStream`` per camera, pick whenever a fresh grasp qualifies;
* ``robot check-calibration`` -- project the surveyed points and report the errors.

Exit codes: 0 done; 1 pick failed / calibration outside tolerance; 2 bad calibration,
arguments or security settings; 3 service unavailable (or unverified, or answering another
frame); 4 robot unavailable; 5 refused (no grasp qualifies, safety) -- nothing moved.
"""

from __future__ import annotations

import argparse
import importlib
import json
import logging
import sys
import time
from collections.abc import Callable
from pathlib import Path
from types import ModuleType

import numpy as np
from pydantic import ValidationError

from grasp.framing import scale_for
from grasp.objects import RULES
from robot import voice
from robot.backends.base import BaxterBackend, RobotError, RobotUnavailable
from robot.calibration import Calibration, CalibrationError, load_calibration
from robot.commands import SYNONYMS, UnknownToolError, parse_command
from robot.detections import GraspCandidates
from robot.pick import PickError
from robot.pipeline import Refused, attempt_pick, pick_until_held
from robot.pose import backproject_plane, project
from robot.selection import SelectionRule, object_request_rule
from robot.settings import RobotSettings
from robot.sources import CapturedFrame, FrameSource, RosTopicSource, open_source
from robot.streaming import CameraStream, GraspClient, InsecureSettings, ServiceUnavailable
from robot.voice import Heard, VoiceError

__all__ = ["main", "build_parser", "with_frame_scale"]

LOG = logging.getLogger("robot")
EXIT_OK, EXIT_FAILED, EXIT_CONFIG, EXIT_SERVICE, EXIT_ROBOT, EXIT_REFUSED = 0, 1, 2, 3, 4, 5
DEFAULT_TOLERANCE_PX = 3.0
RUN_POLL_S = 0.05
SIM_EXTRA = "--sim needs the sim extra: pip install '.[sim]'"
SIM_ONLY_MODULES = ("pybullet", "example_robot_data")  # what the simulated cell has and the robot extra lacks


class FlagError(Exception):
    """A flag that cannot be followed: it needs an extra that is not installed, or its value is unknown."""


# What main reports for each failure (first match): exception types, exit code, log level, message
FAILURES: tuple[tuple[type[Exception] | tuple[type[Exception], ...], int, int, str], ...] = (
    (CalibrationError, EXIT_CONFIG, logging.ERROR, "%s"),
    (FlagError, EXIT_CONFIG, logging.ERROR, "%s"),
    (VoiceError, EXIT_CONFIG, logging.ERROR, "%s; nothing moved"),
    (InsecureSettings, EXIT_CONFIG, logging.ERROR, "security settings: %s; nothing moved"),
    (ServiceUnavailable, EXIT_SERVICE, logging.ERROR, "grasp service unavailable: %s; nothing moved"),
    (RobotUnavailable, EXIT_ROBOT, logging.ERROR, "robot unavailable: %s; nothing moved"),
    (Refused, EXIT_REFUSED, logging.WARNING, "refused: %s; nothing moved"),
    ((PickError, RobotError), EXIT_FAILED, logging.ERROR, "pick failed: %s"),
)
FAILURES_CAUGHT = tuple(t for types, *_ in FAILURES for t in (types if isinstance(types, tuple) else (types,)))


def _floats(text: str, n: int) -> tuple[float, ...]:
    vals = tuple(float(v) for v in text.split(","))
    if len(vals) != n:
        raise argparse.ArgumentTypeError(f"expected {n} comma-separated numbers, got {text!r}")
    return vals


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="robot", description="Grasp-service robot client (Baxter).")
    ap.add_argument("--log-level", default=None)
    sub = ap.add_subparsers(dest="command", required=True)

    def common(p: argparse.ArgumentParser) -> None:
        p.add_argument("--config", required=True, help="calibration YAML (robot/configs/*.yaml)")
        p.add_argument("--service", help="grasp service gRPC address host:port")
        p.add_argument("--model", help="multi, multi-avg (the multi-grasp net averaged over the input's symmetries, "
                                        "8x dearer) or single (default: the default of models/manifest.json)")
        p.add_argument("--backend", choices=["dry-run", "rosbridge", "rospy"], help="robot backend")
        p.add_argument("--rosbridge", help="rosbridge host:port")
        p.add_argument("--ros-master-uri")
        p.add_argument("--source", help="camera: device index, video file, URL, image directory, or 'ros'")
        p.add_argument(
            "--select",
            choices=["best", "nearest", "box", "first"],
            help="best score (default), nearest --centroid, inside --box, or the service's first (its rule's choice)",
        )
        p.add_argument("--centroid", type=lambda s: _floats(s, 2), help="x,y pixels (for --select nearest)")
        p.add_argument("--box", type=lambda s: _floats(s, 4), help="x0,y0,x1,y1 pixels (for --select box)")
        p.add_argument("--label", help="take centroid/box from the service's detected object of this label")
        p.add_argument(
            "--rule",
            choices=list(RULES),
            help="with --object/--say/--label: the service's grasp rule on the object (default: its default, "
            "highest_score)",
        )
        p.add_argument("--min-score", type=float, help="grasps below this score never qualify (default 0)")
        p.add_argument(
            "--no-depth",
            dest="use_depth",
            action="store_false",
            default=None,
            help="ignore depth images: use the table plane",
        )
        p.add_argument(
            "--scale",
            type=float,
            help="network px per camera px sent to the service (0, the default: from the calibration for a fixed "
            "camera, so the table reaches the net at its training size; the service's default for a hand camera)",
        )

    pick = sub.add_parser("pick", help="one pick (or --sim trials)")
    common(pick)
    pick.add_argument("--sim", action="store_true", help="simulated Baxter in PyBullet, N trials")
    pick.add_argument("--trials", type=int, default=20)
    pick.add_argument("--seed", type=int, default=0)
    pick.add_argument("--objects", metavar="POOL",
                      help="--sim: held-out random_urdfs 900-999 (the default; reported figures), validation "
                      "800-899 (for choosing settings), or cubes")
    pick.add_argument("--plan-only", action="store_true", help="stop after IK: no motion")
    pick.add_argument(
        "--attempts", type=int, help="picks on fresh frames while the gripper holds nothing after the lift "
        "(default: the calibration's pick.attempts)",
    )
    pick.add_argument(
        "--carry-speed-ratio", type=float, help="the joints' speed ratio from the close to the release, in (0, 1] "
        "(default: the calibration's pick.carry_speed_ratio; 0.3, the SDK's default, moves as the rest of the pick)",
    )
    pick.add_argument(
        "--refit", action=argparse.BooleanOptionalAction, default=None,
        help="when every grasp is refused, try them fitted to the object (default: the calibration's pick.refit)",
    )
    pick.add_argument(
        "--finger-gap", type=float, metavar="M",
        help="--sim only, a what-if: the fingers mounted to close to M metres with the same travel, in the "
        "simulated cell and the calibration's gripper range (default: the calibration's min_opening)",
    )
    pick.add_argument(
        "--tip-clearance", type=float, metavar="M",
        help="--sim only, a what-if: the fingertips brought down to M metres above the table (default: the "
        "calibration's gripper.table_clearance)",
    )
    pick.add_argument(
        "--absent",
        type=float,
        help="--sim with --object/--say: fraction of trials on a scene without the tool (default: "
        "sim.defaults.ABSENT_TOOL_FRACTION)",
    )
    pick.add_argument(
        "--scene-start", type=int,
        help="--sim with --object/--say: first held-out tool scene (default: sim.defaults.HELDOUT_TOOL_SCENE_START)",
    )
    pick.add_argument("--report", metavar="JSON", help="also write the JSON summary to this file (--sim: the "
                      "trials'; else the attempts; with --say-wav/--listen: what was heard, its confidence, the tool)")
    pick.add_argument(
        "--object",
        help="pick this tool class: the service's detector finds it (e.g. pliers); with --sim: tool scenes",
    )
    pick.add_argument("--say", metavar="TEXT", help='a text command naming the tool, e.g. "give me the pliers"')
    pick.add_argument("--say-wav", metavar="FILE", help="a spoken command: a 16-bit PCM WAV (the voice extra)")
    pick.add_argument("--listen", action="store_true", help="a spoken command from the microphone (the voice extra)")
    pick.add_argument("--voice-min-confidence", type=float, help="spoken commands heard below this confidence move "
                      "nothing (default: robot.voice.MIN_CONFIDENCE, chosen on validation recordings)")
    pick.add_argument(
        "--classes", help=f"comma list of classes --say may name (default: {','.join(SYNONYMS)})", default=""
    )
    run = sub.add_parser("run", help="continuous loop over a DetectStream")
    common(run)
    run.add_argument("--max-picks", type=int, default=0, help="stop after N picks (0: forever)")
    run.add_argument("--duration", type=float, default=0.0, help="stop after S seconds (0: forever)")
    chk = sub.add_parser("check-calibration", help="project the check points and report errors")
    chk.add_argument("--config", required=True)
    chk.add_argument("--sim", action="store_true", help="measure the points in the simulated camera")
    chk.add_argument("--endpoint", type=lambda s: _floats(s, 7), help="x,y,z,qx,qy,qz,qw (hand-eye)")
    chk.add_argument("--tolerance-px", type=float, default=DEFAULT_TOLERANCE_PX)
    return ap


def settings_from_flags(args: argparse.Namespace) -> RobotSettings:
    """The program's one settings object: :class:`RobotSettings` (defaults, ``ROBOT_*``) with every flag that
    was given mapped onto the field of the same name."""
    given = {k: v for k, v in vars(args).items() if k in RobotSettings.model_fields and v is not None}
    return RobotSettings(**given)


def _rule(s: RobotSettings, label: str | None) -> SelectionRule:
    """The robot's selection rule from the settings (``label``: ``--label``, or the requested object)."""
    if s.rule:
        if s.rule not in RULES:
            raise CalibrationError(f"rule must be one of {list(RULES)}, got {s.rule!r}")
        if not label:
            raise CalibrationError(f"--rule {s.rule} applies to object requests: give --object, --say or --label")
    if s.select == "nearest" and s.centroid is None and label is None:
        raise CalibrationError("--select nearest needs --centroid or --label")
    if s.select == "box" and s.box is None and label is None:
        raise CalibrationError("--select box needs --box or --label")
    return SelectionRule(mode=s.select, centroid=s.centroid, box=s.box, label=label, min_score=s.min_score)


def connect_backend(s: RobotSettings, limb: str) -> BaxterBackend:
    """The configured backend (raises :class:`RobotUnavailable` with the reason)."""
    if s.backend == "dry-run":
        from robot.backends.dryrun import DryRunBackend

        return DryRunBackend(limb)
    if s.backend == "rosbridge":
        from robot.backends.rosbridge import connect_rosbridge

        host, _, port = s.rosbridge.rpartition(":")
        return connect_rosbridge(host or "localhost", int(port), limb, timeout_s=s.connect_timeout_s)
    if s.backend == "rospy":
        from robot.backends.rospy_backend import connect_rospy

        return connect_rospy(s.ros_master_uri, limb)
    raise RobotUnavailable(f"unknown backend {s.backend!r}")


def _source(s: RobotSettings, calib: Calibration, robot: BaxterBackend) -> FrameSource:
    pose_provider = robot.endpoint_pose if calib.hand_eye else None
    if s.source in (None, "ros"):
        transport = getattr(robot, "transport", None)
        if transport is None:
            raise RobotUnavailable("--source ros needs the rosbridge or rospy backend (or give --source)")
        from robot.backends.baxter_ros import topics

        topic = calib.camera.topic or topics(calib.pick.limb)["camera"][0]
        return RosTopicSource(transport.subscribe, topic, pose_provider=pose_provider)
    return open_source(s.source, pose_provider=pose_provider)


def _classes(args: argparse.Namespace) -> list[str]:
    """The classes a command may name (``--classes``, else the six tools)."""
    return [c.strip() for c in args.classes.split(",") if c.strip()] or list(SYNONYMS)


def _heard(args: argparse.Namespace, s: RobotSettings) -> tuple[Heard, float] | None:
    """The spoken command of ``--say-wav`` / ``--listen`` and the monotonic time its speech ended (None
    without either); the robot says what it heard."""
    if not (args.say_wav or args.listen):
        return None
    if sum(map(bool, (args.say_wav, args.listen, args.say, args.object))) > 1:
        raise FlagError("give one of --object, --say, --say-wav, --listen")
    recogniser = voice.Recogniser(_classes(args), s.voice_min_confidence)
    if args.listen:
        pcm, ended = voice.listen(s.listen_max_s)
    else:
        pcm, ended = voice.read_wav(args.say_wav), None
    heard = recogniser.hear(pcm)
    ended = ended if ended is not None else time.monotonic() - heard.decode_s
    LOG.info("heard %r (confidence %s): %s", heard.text, heard.to_json()["confidence"], heard.reason)
    voice.say(heard.reply(), wait=not heard.accepted)  # a refusal waits for the reply; a pick need not
    return heard, ended


def _stamp_first_motion(robot: BaxterBackend, record: dict, since: float) -> None:
    """Record in ``record`` the seconds from ``since`` to the robot's first joint motion."""
    move = robot.move_to_joints

    def stamped(*a, **k):  # noqa: ANN002, ANN003, ANN202 -- the backend's own signature
        record.setdefault("speech_end_to_first_motion_s", round(time.monotonic() - since, 4))
        return move(*a, **k)

    robot.move_to_joints = stamped


def _write_report(path: str | None, data: dict) -> None:
    if path:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        Path(path).write_text(json.dumps(data) + "\n")


def _requested_object(args: argparse.Namespace) -> str | None:
    """The tool asked for by ``--object`` or ``--say`` (Refused, with the reason, for unknown words)."""
    if args.say:
        try:
            return parse_command(args.say, _classes(args)).cls
        except UnknownToolError as e:
            raise Refused(str(e)) from None
    return args.object or None


def _cell(module: str) -> ModuleType:
    """``sim.cell.<module>``, the simulated cell's, imported only now (:class:`FlagError` without PyBullet)."""
    try:
        return importlib.import_module(f"sim.cell.{module}")
    except ModuleNotFoundError as e:
        if e.name and e.name.split(".")[0] in SIM_ONLY_MODULES:
            raise FlagError(f"{SIM_EXTRA} (no module {e.name!r})") from None
        raise


def _given(**flags: object) -> dict:
    """The flags that were given (the rest keep the run config's defaults)."""
    return {k: v for k, v in flags.items() if v is not None}


SimRun = Callable[[Calibration, Callable[[CapturedFrame], GraspCandidates], SelectionRule], dict]


def _sim_run(args: argparse.Namespace, s: RobotSettings, wanted: str | None) -> SimRun:
    """The ``--sim`` trials, configured before the service is asked: single held-out objects, or (``wanted``)
    fetching a tool from tool scenes.  ``run(calib, detect, rule)`` returns the JSON summary."""
    if not wanted:
        picks = _cell("picks")
        try:
            cfg = picks.SimRunConfig(trials=args.trials, seed=args.seed, use_depth=s.use_depth,
                                     **_given(objects=args.objects))
        except ValueError as e:
            raise FlagError(f"--objects: {e}") from None
        return lambda calib, detect, rule: picks.run_sim_picks(calib, detect, cfg, rule)
    tools = _cell("tools")
    cfg = tools.ToolRunConfig(trials=args.trials, seed=args.seed, use_depth=s.use_depth, wanted=wanted,
                              **_given(start=args.scene_start, absent=args.absent))

    def run(calib: Calibration, detect: Callable[[CapturedFrame], GraspCandidates], rule: SelectionRule) -> dict:
        try:
            return tools.run_tool_picks(calib, detect, cfg, rule, warn=_warn)
        except tools.UnknownSimTool as e:
            raise Refused(str(e)) from None

    return run


def _warn(text: str) -> None:
    """The operator's visual warning: on stderr whatever the log level."""
    print(f"WARNING: {text}", file=sys.stderr, flush=True)


def with_frame_scale(s: RobotSettings, calib: Calibration) -> RobotSettings:
    """``scale`` 0 with a fixed camera: the one that shows the table at the model's training size
    (grasp.framing.scale_for); a hand camera's distance changes with the arm, so it keeps the service's default."""
    if s.scale or calib.hand_eye:
        return s
    mpp = calib.table_metres_per_pixel()
    scale = scale_for(mpp)
    LOG.info("frame scale %.3f network px per camera px (camera %.3f mm per pixel at the table)", scale, mpp * 1e3)
    return s.model_copy(update={"scale": scale})


def _with_section(calib: Calibration, section: str, update: dict) -> Calibration:
    """The calibration with ``update`` in its ``section`` (``pick``, ``gripper``), validated there."""
    if not update:
        return calib
    part = getattr(calib, section)
    try:
        part = part.model_validate({**part.model_dump(), **update})
    except ValidationError as e:
        raise CalibrationError(f"{section}: {e.errors()[0]['loc'][0]}: {e.errors()[0]['msg']}") from None
    return calib.model_copy(update={section: part})


def _with_pick_flags(calib: Calibration, args: argparse.Namespace) -> Calibration:
    """The calibration with ``--attempts`` / ``--carry-speed-ratio`` / ``--[no-]refit`` in its ``pick`` section."""
    update = {"attempts": args.attempts, "carry_speed_ratio": args.carry_speed_ratio, "refit": args.refit}
    return _with_section(calib, "pick", {k: v for k, v in update.items() if v is not None})


def _with_fingers(calib: Calibration, args: argparse.Namespace) -> Calibration:
    """The calibration with the what-if fingers: ``--finger-gap`` moves its gripper range to start there (the
    travel kept; the simulated cell mounts its fingers to match, :class:`sim.cell.world.SimWorld`),
    ``--tip-clearance`` sets ``gripper.table_clearance``.  A real gripper's fingers are what they are, so both
    are refused without ``--sim``."""
    g = calib.gripper
    update = {}
    if args.finger_gap is not None:
        update |= {"min_opening": args.finger_gap, "max_opening": args.finger_gap + g.max_opening - g.min_opening}
    if args.tip_clearance is not None:
        update["table_clearance"] = args.tip_clearance
    if update and not args.sim:
        raise CalibrationError("--finger-gap / --tip-clearance are what-ifs for the simulated cell: give --sim")
    return _with_section(calib, "gripper", update)


def cmd_pick(args: argparse.Namespace, s: RobotSettings) -> int:
    calib = _with_fingers(_with_pick_flags(load_calibration(args.config), args), args)
    s = with_frame_scale(s, calib)
    spoken = _heard(args, s)
    record = {"voice": spoken[0].to_json()} if spoken else {}
    if spoken and not spoken[0].accepted:
        _write_report(args.report, {**record, "moved": False})
        raise Refused(f"heard {spoken[0].text!r}: {spoken[0].reason}")
    wanted = spoken[0].tool if spoken else _requested_object(args)
    label = wanted or s.label
    rule = _rule(s, label)
    if wanted:  # the service returns only grasps on it, ordered by its rule: see robot.selection
        rule = object_request_rule(rule, wanted)
        LOG.info("asking the service for grasps on the %s", wanted)
    sim_run = _sim_run(args, s, wanted) if args.sim else None
    with GraspClient(s.stream_settings(label)) as client:
        client.wait_ready()
        if sim_run:
            summary = {**sim_run(calib, client.detect, rule), **record}
            _write_report(args.report, summary)
            print(json.dumps(summary))
            return EXIT_OK
        robot = connect_backend(s, calib.pick.limb)
        if spoken:
            _stamp_first_motion(robot, record, spoken[1])
        attempts = []
        try:
            with _source(s, calib, robot) as source:
                attempts = pick_until_held(
                    robot,
                    _looks(source, client, wanted),
                    calib,
                    rule,
                    s.use_depth,
                    plan_only=args.plan_only,
                )
            for a in attempts:
                if a.done:
                    print(json.dumps(a.to_json()))
            if len(attempts) > 1 and not attempts[-1].done:  # the arm moved: a failed pick, not a refusal
                raise PickError(f"nothing held after {len(attempts) - 1} attempt(s); then {attempts[-1].reason}")
            attempts[-1].raise_if_stopped()
        finally:
            robot.close()
            done = [a.to_json() for a in attempts if a.done]
            stopped = attempts[-1].reason if attempts and not attempts[-1].done else ""
            moved = any(d["moved"] for d in done)
            _write_report(args.report, {**record, "moved": moved, "attempts": done, "stopped": stopped})
    return EXIT_OK


def _looks(
    source: FrameSource, client: GraspClient, wanted: str | None
) -> Callable[[], tuple[GraspCandidates, CapturedFrame] | None]:
    """``look()`` for :func:`robot.pipeline.pick_until_held` on the real cell: a frame and the service's answer.
    The first look refuses when the camera gives nothing or the requested tool is not found; a retry just stops."""
    first = True

    def look() -> tuple[GraspCandidates, CapturedFrame] | None:
        nonlocal first
        was_first, first = first, False
        frame = source.read()
        if frame is None:
            if was_first:
                raise Refused("the camera gave no frame")
            return None
        det = client.detect(frame)
        if wanted and not det.found:
            if was_first:
                raise Refused(f"no {wanted} on the table (the service did not detect one in frame {det.frame_id})")
            return None
        return det, frame

    return look


def cmd_run(args: argparse.Namespace, s: RobotSettings) -> int:
    calib = load_calibration(args.config)
    s = with_frame_scale(s, calib)
    rule = _rule(s, s.label)
    ss = s.stream_settings(s.label)
    with GraspClient(ss) as probe:
        probe.wait_ready()
    robot = connect_backend(s, calib.pick.limb)
    picks, t_end = 0, time.monotonic() + args.duration if args.duration else float("inf")
    try:
        with _source(s, calib, robot) as source, CameraStream(source, ss) as stream:
            after, settled_ns = 0, 0
            while time.monotonic() < t_end and (not args.max_picks or picks < args.max_picks):
                item = stream.wait_result(after, timeout_s=RUN_POLL_S * 20)
                if item is None:
                    if stream.exhausted:
                        break
                    continue
                det, frame = item
                after = det.frame_id
                if det.capture_time_ns < settled_ns:
                    continue  # captured while the arm was still moving
                if det.age_s() > calib.pick.max_age_s:
                    LOG.warning(
                        "frame %d is %.2f s old (limit %.2f s): not acting",
                        det.frame_id,
                        det.age_s(),
                        calib.pick.max_age_s,
                    )
                    continue
                attempt = attempt_pick(robot, det, frame, calib, rule, s.use_depth)
                try:
                    attempt.raise_if_stopped()
                    print(json.dumps(attempt.to_json()), flush=True)
                    picks += 1
                    settled_ns = time.time_ns()
                except Refused as e:
                    LOG.warning("frame %d: %s; not moving", det.frame_id, e)
                except PickError as e:
                    LOG.error("frame %d: pick failed: %s", det.frame_id, e)
    finally:
        robot.close()
    print(json.dumps({"picks": picks}))
    return EXIT_OK


def cmd_check(args: argparse.Namespace, s: RobotSettings) -> int:
    calib = load_calibration(args.config)
    if not calib.check_points:
        raise CalibrationError(f"{args.config} has no check_points")
    endpoint = None
    if calib.hand_eye:
        if args.endpoint is None:
            raise CalibrationError("a hand-eye calibration needs --endpoint x,y,z,qx,qy,qz,qw")
        endpoint = (np.array(args.endpoint[:3]), np.array(args.endpoint[3:]))
    t = calib.base_from_camera(endpoint)
    base = np.array([cp.base for cp in calib.check_points])
    predicted = project(calib.camera, t, base)
    if args.sim:
        measured = _cell("markers").marker_pixels(calib)
    else:
        measured = np.array([cp.pixel if cp.pixel is not None else (np.nan, np.nan) for cp in calib.check_points])
    points, px_err, m_err = [], [], []
    for i, cp in enumerate(calib.check_points):
        e_px = float(np.linalg.norm(predicted[i] - measured[i]))
        back = (
            backproject_plane(calib.camera, t, measured[i : i + 1], cp.base[2])[0]
            if np.isfinite(measured[i]).all()
            else np.full(3, np.nan)
        )
        e_m = float(np.linalg.norm(back - base[i]))
        points.append(
            {
                "name": cp.name,
                "predicted_px": np.round(predicted[i], 2).tolist(),
                "measured_px": np.round(measured[i], 2).tolist(),
                "error_px": round(e_px, 3),
                "backprojection_error_m": round(e_m, 5),
            }
        )
        px_err.append(e_px)
        m_err.append(e_m)
    ok = bool(np.all(np.isfinite(px_err)) and max(px_err) <= args.tolerance_px)
    print(
        json.dumps(
            {
                "points": points,
                "mean_error_px": round(float(np.mean(px_err)), 3),
                "max_error_px": round(float(np.max(px_err)), 3),
                "max_backprojection_error_m": round(float(np.max(m_err)), 5),
                "tolerance_px": args.tolerance_px,
                "ok": ok,
            }
        )
    )
    return EXIT_OK if ok else EXIT_FAILED


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``robot`` console script."""
    args = build_parser().parse_args(argv)
    s = settings_from_flags(args)
    logging.basicConfig(
        level=s.log_level.upper(),
        stream=sys.stderr,
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
    )
    handlers = {"pick": cmd_pick, "run": cmd_run, "check-calibration": cmd_check}
    try:
        return handlers[args.command](args, s)
    except FAILURES_CAUGHT as e:
        exit_code, level, text = next(f[1:] for f in FAILURES if isinstance(e, f[0]))
        LOG.log(level, text, e)
        return exit_code

if __name__ == "__main__":
    raise SystemExit(main())
