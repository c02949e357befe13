"""The robot client installed alone: a fresh venv with only the ``robot`` extra (no PyBullet, torch or
onnxruntime) runs ``robot pick --backend dry-run`` against the real service, and ``--sim`` names the extra it needs.

The venv is built with pip from this machine's configured package index (offline here), from a copy of the
packaged sources, so what the wheel holds (packages, package data) is what runs.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from test_service_integration import service_target  # noqa: F401 (the real service fixture)

from robot.calibration import load_calibration
from robot.cli import EXIT_CONFIG, EXIT_OK, SIM_EXTRA
from robot.pose import backproject_plane

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[2]
# what the wheel is built from (robot_emulator too: the packaging must leave it out)
SOURCES = ("pyproject.toml", "README.md", "grasp", "grasp_cli", "grasp_rpc", "service", "export", "sim", "robot",
           "robot_emulator")
ABSENT = ("pybullet", "torch", "onnxruntime", "example_robot_data", "robot_emulator")
PRESENT = ("robot.cli", "robot.backends.dryrun", "robot.backends.rosbridge", "robot.streaming", "sim")
INSTALL_TIMEOUT_S = 300
RUN_TIMEOUT_S = 120
SIM_CONFIG = "sim_fixed_camera.yaml"
TABLE_RGB, BAR_RGB = (185, 175, 160), (40, 60, 150)
BAR_M = (0.02, 0.08)  # the bar's width (across, along the image's x) and length, metres on the table


@pytest.fixture(scope="module")
def thin_venv(tmp_path_factory) -> Path:
    """``bin/`` of a venv holding the project with the ``robot`` extra only."""
    root = tmp_path_factory.mktemp("thin")
    src = root / "src"
    for name in SOURCES:
        if (REPO / name).is_dir():
            shutil.copytree(REPO / name, src / name, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
        else:
            src.mkdir(exist_ok=True)
            shutil.copy2(REPO / name, src / name)
    venv = root / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, timeout=RUN_TIMEOUT_S)
    out = subprocess.run(
        [str(venv / "bin" / "python"), "-m", "pip", "install", "-q", f"{src}[robot]"],
        capture_output=True, text=True, timeout=INSTALL_TIMEOUT_S, cwd=root,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    return venv / "bin"


def _run(bin_dir: Path, *argv: str) -> subprocess.CompletedProcess:
    """Run a venv command outside the checkout (so nothing is imported from it)."""
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    return subprocess.run([str(bin_dir / argv[0]), *argv[1:]], capture_output=True, text=True,
                          timeout=RUN_TIMEOUT_S, cwd=bin_dir.parent, env=env)


def test_the_robot_extra_leaves_out_pybullet_torch_and_onnxruntime(thin_venv):
    check = (f"import importlib.util as u; print([m for m in {ABSENT!r} if u.find_spec(m)]);"
             f"import importlib; [importlib.import_module(m) for m in {PRESENT!r}]")
    out = _run(thin_venv, "python", "-c", check)
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.strip() == "[]"  # none of them installed
    out = _run(thin_venv, "python", "-c", "import pybullet")
    assert out.returncode != 0 and "No module named 'pybullet'" in out.stderr


def _installed_config(bin_dir: Path) -> str:
    out = _run(bin_dir, "python", "-c", "from robot.calibration import CONFIGS; print(CONFIGS)")
    assert out.returncode == 0, out.stderr[-3000:]
    config = Path(out.stdout.strip()) / SIM_CONFIG
    assert config.is_file() and REPO not in config.parents  # the wheel's package data, not the checkout's
    return str(config)


def _bar_frames(directory: Path, config: str) -> Path:
    """A camera frame of the cell's table with a bar at its centre (the camera looks nearly straight down)."""
    calib = load_calibration(config)
    px_per_m = 1.0 / calib.table_metres_per_pixel()
    w, h = calib.camera.width, calib.camera.height
    rgb = np.full((h, w, 3), TABLE_RGB, np.uint8)
    half_x, half_y = (round(m * px_per_m / 2) for m in BAR_M)
    rgb[h // 2 - half_y : h // 2 + half_y, w // 2 - half_x : w // 2 + half_x] = BAR_RGB
    directory.mkdir()
    cv2.imwrite(str(directory / "frame.png"), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    return directory


def test_dry_run_pick_against_the_real_service(thin_venv, service_target, tmp_path):  # noqa: F811
    config = _installed_config(thin_venv)
    frames = _bar_frames(tmp_path / "frames", config)
    out = _run(thin_venv, "robot", "--log-level", "INFO", "pick", "--backend", "dry-run", "--config", config,
               "--service", service_target, "--source", str(frames))
    assert out.returncode == EXIT_OK, out.stderr[-3000:]
    attempt = json.loads(out.stdout.strip().splitlines()[-1])
    assert attempt["moved"] and attempt["pick"]["ok"], attempt
    calib = load_calibration(config)
    pose = attempt["pose"]
    assert pose["frame_id"] == "base"
    assert calib.gripper.min_opening <= pose["opening_m"] <= calib.gripper.max_opening
    t = calib.base_from_camera()
    bar = backproject_plane(calib.camera, t, np.array([[calib.camera.width / 2, calib.camera.height / 2]]),
                            calib.table_height)[0]
    assert np.hypot(*(np.array(pose["position"][:2]) - bar[:2])) < BAR_M[1] / 2, pose  # on the bar
    assert "dry-run" in out.stderr and "joint_command" in out.stderr  # the commands a robot would have got


def test_sim_names_the_extra_it_needs(thin_venv):
    config = _installed_config(thin_venv)
    out = _run(thin_venv, "robot", "pick", "--sim", "--config", config, "--service", "127.0.0.1:1", "--model", "multi")
    assert out.returncode == EXIT_CONFIG, out.stderr[-3000:]
    assert SIM_EXTRA in out.stderr
