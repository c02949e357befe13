"""Helpers of the service tests: settings for loopback, a service in a thread or a process, reference results,
images."""

from __future__ import annotations

import asyncio
import contextlib
import functools
import io
import os
import queue
import re
import ssl
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import httpx
import numpy as np
import onnxruntime as ort
from PIL import Image

from grasp.framing import frame_to_input
from grasp.postprocess import grasps_to_json, rank_grasps
from service.app import Service
from service.descriptors import file_limit_setter
from service.engine import find_model
from service.settings import Settings

START_TIMEOUT_S = 60.0
cached_model = functools.cache(find_model)  # reading a folder's models opens each of them
STOP_TIMEOUT_S = 30.0
POLL_S = 0.02
LISTENING = re.compile(r"listening: HTTP on http://([\d.]+):(\d+) .* gRPC on ([\d.]+):(\d+)")


class ServiceProcess:
    """``python -m service`` on free loopback ports, its log lines collected as they come."""

    def __init__(self, models_dir: Path, file_limit: int | None = None, **env: str) -> None:
        """``file_limit``: the process's ``RLIMIT_NOFILE``, soft and hard (as ``ulimit -n`` would set it)."""

        self.proc = subprocess.Popen(
            [sys.executable, "-m", "service", "--models", str(models_dir), "--host", "127.0.0.1",
             "--http-port", "0", "--grpc-port", "0"],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, preexec_fn=file_limit_setter(file_limit),
            env={**os.environ, "GRASP_WARMUP_RUNS": "1", **env})
        self.lines: queue.Queue[str] = queue.Queue()
        self.log: list[str] = []
        threading.Thread(target=self._pump, daemon=True).start()
        match = self.wait_for(LISTENING)
        self.url = f"http://{match.group(1)}:{match.group(2)}"
        self.grpc_target = f"{match.group(3)}:{match.group(4)}"

    def _pump(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.put(line)

    def wait_for(self, pattern: re.Pattern | str, timeout_s: float = START_TIMEOUT_S) -> re.Match:
        pattern = re.compile(pattern) if isinstance(pattern, str) else pattern
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            try:
                line = self.lines.get(timeout=0.1)
            except queue.Empty:
                if self.proc.poll() is not None:
                    break
                continue
            self.log.append(line)
            if m := pattern.search(line):
                return m
        raise AssertionError(f"no log line matching {pattern.pattern!r}; log so far:\n{''.join(self.log)}")

    def finish(self, timeout_s: float) -> int:
        rc = self.proc.wait(timeout_s)
        while not self.lines.empty():
            self.log.append(self.lines.get())
        return rc

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()


def make_settings(models_dir: Path, **overrides) -> Settings:
    """Loopback, free ports, quick warm-up."""
    base = {"host": "127.0.0.1", "http_port": 0, "grpc_port": 0, "models_dir": models_dir, "sessions": 2,
            "warmup_runs": 1, "shutdown_grace_s": 5.0}
    return Settings(**{**base, **overrides})


@dataclass
class Running:
    """A service running in a background thread."""

    service: Service
    thread: threading.Thread

    @property
    def url(self) -> str:
        scheme = "https" if self.service.tls is not None else "http"
        return f"{scheme}://127.0.0.1:{self.service.http_port}"

    @property
    def grpc_target(self) -> str:
        return f"127.0.0.1:{self.service.grpc_port}"

    def metric(self, name: str, **labels: str) -> float:
        value = self.service.metrics.registry.get_sample_value(name, labels)
        return 0.0 if value is None else value


def wait_until(predicate: Callable[[], object], what: str, timeout_s: float = START_TIMEOUT_S) -> None:
    """Poll ``predicate`` until true; TimeoutError naming ``what`` otherwise."""
    end = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > end:
            raise TimeoutError(f"timed out waiting for {what}")
        time.sleep(POLL_S / 4)


async def wait_until_async(predicate: Callable[[], object], what: str, timeout_s: float = START_TIMEOUT_S) -> None:
    """:func:`wait_until` without blocking the event loop."""
    end = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > end:
            raise TimeoutError(f"timed out waiting for {what}")
        await asyncio.sleep(POLL_S / 4)


def wait_ready(url: str, alive: Callable[[], bool], timeout_s: float = START_TIMEOUT_S,
               ca: Path | None = None) -> None:
    """Poll ``/v2/health/ready`` until 200 (over TLS verified against ``ca`` when given); fail if
    ``alive()`` turns false or time runs out."""
    end = time.monotonic() + timeout_s
    verify = ssl.create_default_context(cafile=ca) if ca is not None else True
    with httpx.Client(base_url=url, verify=verify) as client:
        while time.monotonic() < end:
            if client.get("/v2/health/ready").status_code == 200:
                return
            if not alive():
                raise RuntimeError("the service died during start-up")
            time.sleep(POLL_S)
    raise TimeoutError(f"{url} did not become ready in {timeout_s} s")


@contextlib.contextmanager
def running(settings: Settings, ca: Path | None = None) -> Iterator[Running]:
    """Start a real service (HTTP + gRPC on loopback) and wait until it is ready; stop it after.

    ``ca``: the CA of the service's certificate, when the settings turn TLS on."""
    service = Service(settings)
    thread = threading.Thread(target=service.serve, args=(False,), daemon=True,
                              name="service-under-test")
    thread.start()
    assert service.listening.wait(START_TIMEOUT_S), "the service did not start listening"
    run = Running(service, thread)
    wait_ready(run.url, thread.is_alive, ca=ca)
    try:
        yield run
    finally:
        service.request_stop()
        thread.join(STOP_TIMEOUT_S)
        assert not thread.is_alive(), "the service did not stop"


def encode(rgb: np.ndarray, fmt: str = "JPEG", **save_args) -> bytes:
    """An array (H, W[, C]) as image bytes."""
    buf = io.BytesIO()
    Image.fromarray(rgb).save(buf, format=fmt, **save_args)
    return buf.getvalue()


def camera_frame(width: int = 640, height: int = 480, seed: int = 0) -> np.ndarray:
    """A smooth synthetic RGB frame (H, W, 3) uint8 with some structure for the network to see."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:height, 0:width]
    img = np.stack([(xx * 255 // max(width - 1, 1)), (yy * 255 // max(height - 1, 1)),
                    np.full_like(xx, 128)], axis=2).astype(np.uint8)
    for _ in range(5):
        x0, y0 = rng.integers(0, width - 60), rng.integers(0, height - 40)
        img[y0:y0 + 40, x0:x0 + 60] = rng.integers(0, 255, 3)
    return img


def reference_grasps(models_dir: Path, model: str, rgb: np.ndarray, scale: float, top_k: int = 5,
                     min_score: float = 0.0) -> list[dict]:
    """What the service should answer for ``model`` (alias or name), straight from onnxruntime and ``grasp``."""
    info = cached_model(models_dir, model)
    sess = ort.InferenceSession(str(info.path), providers=["CPUExecutionProvider"])
    net, framing = frame_to_input(rgb, info.input_size, scale)
    rects, scores = sess.run(["rects", "scores"], {"image": net.transpose(2, 0, 1)[None].astype(np.float32)})
    ranked = rank_grasps(rects[0], scores[0], top_k=top_k, min_score=min_score)
    return grasps_to_json(framing.to_frame(ranked.rects), ranked.scores)


def assert_same_grasps(got: list[dict], want: list[dict], rel: float = 1e-3, abs_px: float = 0.05) -> None:
    """Same ranked grasps up to float32 noise."""
    assert len(got) == len(want), (len(got), len(want))
    for g, w in zip(got, want, strict=True):
        assert set(g) == set(w)
        np.testing.assert_allclose(g["center"], w["center"], rtol=rel, atol=abs_px)
        np.testing.assert_allclose(g["corners"], w["corners"], rtol=rel, atol=abs_px)
        keys = ("width", "height", "score")
        np.testing.assert_allclose([g[k] for k in keys], [w[k] for k in keys], rtol=rel, atol=1e-4)
        np.testing.assert_allclose(g["angle"], w["angle"], atol=1e-3)


def read_rgb(path: Path) -> np.ndarray:
    with Image.open(path) as im:
        return np.asarray(im.convert("RGB"))
