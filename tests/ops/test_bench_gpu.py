"""loadtest/bench_gpu.py, the command: its --quick run on the CPU writes the report and plot it promises, and a
GPU run on a host without the GPU provider stops at once with a clear message."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import onnxruntime as ort
import pytest
from PIL import Image

REPO = Path(__file__).resolve().parents[2]
BENCH = REPO / "loadtest" / "bench_gpu.py"
RUN_TIMEOUT_S = 300


def _run(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(BENCH), *args], capture_output=True, text=True, cwd=cwd,
                          timeout=RUN_TIMEOUT_S, check=False, env={**os.environ, "PYTHONPATH": str(REPO)})


@pytest.mark.slow
def test_quick_run_writes_the_report_and_the_plot(tmp_path):
    out = tmp_path / "gpu.json"
    done = _run("--quick", "--skip-cpu-service", "--out", str(out), cwd=tmp_path)
    assert done.returncode == 0, done.stdout + done.stderr
    report = json.loads(out.read_text())
    assert report["plan"]["quick"] is True and report["skipped"] == [] and "errors" not in report
    nets = {(n["provider"], n["precision"], n["io_binding"]) for n in report["network"]}
    assert nets == {("cpu", "fp32", False), ("cpu", "fp32", True), ("cpu", "fp16", False)}
    assert all(r["images_per_s"] > 0 for n in report["network"] for r in n["by_batch"])
    assert report["parity"]["test"]["precision"] == "fp16" and "accuracy" in report["parity"]
    (side,) = report["service"].values()
    assert side["execution"]["io_binding"] is True
    streams = side["phases"]["grpc_streams_2"]
    assert streams["frames_sent"] == 2 * 40 * (0.5 + 2.0) and streams["answered"] > 0
    assert len(streams["stream_p99_ms"]) == 2
    for protocol in ("grpc", "http"):
        closed = side["phases"][f"{protocol}_closed_4"]
        assert closed["throughput_per_s"] > 0 and closed["outcomes"].get("ok", 0) == closed["answered"] > 0
        stages = closed["server_stages"]
        assert all(stages[f"{s}_ms"] > 0 for s in ("decode", "queue", "inference", "postprocess"))
        assert stages["mean_batch"] >= 1
    # the quick check is never reported as a GPU figure
    assert "gpu" not in report["service"] and report["targets"]["grpc_img_per_s"] is None
    with Image.open(out.with_suffix(".png")) as png:
        assert png.size[0] > 800


@pytest.mark.skipif("CUDAExecutionProvider" in ort.get_available_providers(), reason="this onnxruntime has CUDA")
def test_a_gpu_run_without_the_gpu_provider_stops_at_once(tmp_path):
    done = _run("--provider", "cuda", "--out", str(tmp_path / "gpu.json"), cwd=tmp_path)
    assert done.returncode != 0 and not (tmp_path / "gpu.json").exists()
    assert "not in this onnxruntime build" in done.stderr and "onnxruntime-gpu" in done.stderr
