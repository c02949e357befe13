"""Test doubles of the robot tests: a GraspDetector servicer on a real loopback gRPC server, and a bar on the
simulated cell's table as its camera would see it (its grasp rectangle and its depth image)."""

from __future__ import annotations

import math
import threading
import time
from concurrent import futures

import cv2
import grpc
import numpy as np
from grpc_health.v1 import health, health_pb2_grpc

from grasp_rpc.v1 import grasp_pb2, grasp_pb2_grpc
from robot.calibration import CONFIGS  # noqa: F401 (the tests' calibrations, re-exported)
from robot.pose import pixel_rays, project

GRASPS_PER_FRAME = 3


def decode(image: bytes) -> np.ndarray:
    """JPEG/PNG bytes -> RGB (H, W, 3)."""
    bgr = cv2.imdecode(np.frombuffer(image, np.uint8), cv2.IMREAD_COLOR)
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def grid_grasps(w: int, h: int) -> list[tuple[float, float, float, float, float, float]]:
    """Deterministic grasps for a frame size: (cx, cy, w, h, theta, score), best first."""
    return [
        (w * (0.3 + 0.2 * i), h * (0.4 + 0.1 * i), 40.0 + 5 * i, 20.0, 0.3 * i, 0.9 - 0.2 * i)
        for i in range(GRASPS_PER_FRAME)
    ]


def mask_grasp(rgb: np.ndarray) -> list[tuple[float, ...]]:
    """Oracle for the simulator: a rectangle across the short side of the pixels unlike the table.

    The table is one flat colour filling most of the frame, so its colour is the median.
    """
    table = np.median(rgb.reshape(-1, 3), axis=0)
    mask = np.abs(rgb.astype(float) - table).sum(2) > 30
    ys, xs = np.nonzero(mask)
    if len(xs) < 10:
        return []
    (cx, cy), (rw, rh), ang = cv2.minAreaRect(np.column_stack([xs, ys]).astype(np.float32))
    box = cv2.boxPoints(((cx, cy), (rw, rh), ang))
    e1, e2 = box[1] - box[0], box[2] - box[1]
    short = e1 if np.linalg.norm(e1) < np.linalg.norm(e2) else e2
    return [
        (
            float(cx),
            float(cy),
            float(np.linalg.norm(short) * 1.2 + 6),
            20.0,
            float(np.arctan2(-short[1], short[0])),
            0.99,
        )
    ]


def _grasp(cx, cy, w, h, theta, score) -> grasp_pb2.Grasp:
    return grasp_pb2.Grasp(center=grasp_pb2.Point(x=cx, y=cy), width=w, height=h, angle=theta, score=score)


class FakeDetector(grasp_pb2_grpc.GraspDetectorServicer):
    """Answers every frame with :func:`grid_grasps` (or a custom ``grasps(rgb)``); can stall."""

    def __init__(self, grasps=None, objects=()) -> None:
        self.grasps = grasps
        self.objects = list(objects)
        self.frames = 0
        self.streams = 0
        self.stall = threading.Event()
        self.delay_s = 0.0
        self.fail_nth: set[int] = set()  # the n-th frames received (1-based) get a FrameError
        self.scales: list[float] = []
        self.frame_ids: list[int] = []
        self.tamper = None  # a function changing each result before it is sent (an untrustworthy server)

    def _result(self, frame: grasp_pb2.Frame) -> grasp_pb2.GraspResult:
        self.scales.append(frame.scale)
        self.frame_ids.append(frame.frame_id)
        if len(self.scales) in self.fail_nth:
            return grasp_pb2.GraspResult(
                frame_id=frame.frame_id,
                capture_time_ns=frame.capture_time_ns,
                error=grasp_pb2.FrameError(code="deadline_exceeded", message="too slow"),
            )
        rgb = decode(frame.image)
        h, w = rgb.shape[:2]
        rows = self.grasps(rgb) if self.grasps else grid_grasps(w, h)
        self.frames += 1
        return grasp_pb2.GraspResult(
            frame_id=frame.frame_id,
            capture_time_ns=frame.capture_time_ns,
            model=frame.model or "multi",
            model_version="fake-1",
            width=w,
            height=h,
            grasps=[_grasp(*g) for g in rows],
            found=True,
            objects=[grasp_pb2.DetectedObject(label=lab, score=s, box=list(b)) for lab, s, b in self.objects],
        )

    def _answer(self, frame: grasp_pb2.Frame) -> grasp_pb2.GraspResult:
        result = self._result(frame)
        if self.tamper is not None:
            self.tamper(result)
        return result

    def Detect(self, request, context):
        if self.delay_s:
            time.sleep(self.delay_s)
        return self._answer(request)

    def DetectStream(self, request_iterator, context):
        self.streams += 1
        for frame in request_iterator:
            while self.stall.is_set() and context.is_active():
                time.sleep(0.01)
            if not context.is_active():
                return
            yield self._answer(frame)


def serve(servicer: FakeDetector, port: int = 0, credentials: grpc.ServerCredentials | None = None,
          health: health.HealthServicer | None = None) -> tuple[grpc.Server, int]:
    """Start a real gRPC server on 127.0.0.1 (any free port when 0); TLS with ``credentials``; with ``health``
    it also answers grpc.health.v1 (the fake without it answers UNIMPLEMENTED there)."""
    server = grpc.server(
        futures.ThreadPoolExecutor(max_workers=4),
        options=[
            ("grpc.keepalive_permit_without_calls", 1),
            ("grpc.http2.min_recv_ping_interval_without_data_ms", 10000),
            ("grpc.http2.max_pings_without_data", 0),
            ("grpc.so_reuseport", 0),
        ],
    )
    grasp_pb2_grpc.add_GraspDetectorServicer_to_server(servicer, server)
    if health is not None:
        health_pb2_grpc.add_HealthServicer_to_server(health, server)
    address = f"127.0.0.1:{port}"
    bound = (server.add_insecure_port(address) if credentials is None
             else server.add_secure_port(address, credentials))
    if bound == 0:
        raise RuntimeError(f"cannot bind 127.0.0.1:{port}")
    server.start()
    return server, bound


def grasp_pixels(calib, t, centre, closing_yaw, opening):
    """Image rectangle of a grasp whose fingers are ``opening`` apart along ``closing_yaw`` in base."""
    d = np.array([math.cos(closing_yaw), math.sin(closing_yaw), 0.0]) * opening / 2
    f = project(calib.camera, t, np.array([centre - d, centre + d]))
    c = project(calib.camera, t, centre[None])[0]
    v = f[1] - f[0]
    return np.array([c[0], c[1], np.linalg.norm(v), 20.0, math.atan2(-v[1], v[0])])


def bar_depth(calib, t, centre, width, height, closing_yaw, length=0.1):
    """Optical-axis depth (H, W) of the table with a bar on it: ``width`` along ``closing_yaw``, ``height``
    tall, ``length`` across (each pixel's ray meets the bar's top if it lands inside its footprint)."""
    h, w = calib.camera.height, calib.camera.width
    u, v = np.meshgrid(np.arange(w), np.arange(h))
    rays = pixel_rays(calib.camera, np.column_stack([u.ravel(), v.ravel()])) @ t[:3, :3].T
    axis = np.array([math.cos(closing_yaw), math.sin(closing_yaw)])
    across = np.array([-axis[1], axis[0]])
    scale = np.full(len(rays), np.nan)
    for z in (calib.table_height + height, calib.table_height):  # top first, then the table around it
        s = (z - t[2, 3]) / rays[:, 2]
        xy = t[:2, 3] + s[:, None] * rays[:, :2] - centre[:2]
        on = (np.abs(xy @ axis) <= width / 2) & (np.abs(xy @ across) <= length / 2) if z > calib.table_height else True
        scale = np.where(np.isnan(scale) & on, s, scale)
    return scale.reshape(h, w).astype(np.float32)
