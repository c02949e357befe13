"""The robot client imports neither torch, onnxruntime, PyBullet nor ``sim`` (checked in a fresh interpreter);
``--sim`` imports the simulated cell (``sim.cell``) only when given, and says which extra it needs."""

from __future__ import annotations

import pkgutil
import subprocess
import sys

from robot_testlib import CONFIGS

import robot
from robot.cli import EXIT_CONFIG, SIM_EXTRA, SIM_ONLY_MODULES

FORBIDDEN = ("torch", "onnxruntime", "sim", *SIM_ONLY_MODULES)
# a meta-path hook makes any attempt fail as a missing package would, and sys.modules is checked afterwards
BLOCK = """
import importlib, importlib.abc, sys
FORBIDDEN = {forbidden!r}
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in FORBIDDEN:
            raise ModuleNotFoundError(f"robot client imported {{name}}", name=name)
sys.meta_path.insert(0, Block())
"""
SCRIPT = BLOCK + """
for mod in {modules!r}:
    importlib.import_module(mod)
loaded = sorted(m for m in sys.modules if m.split(".")[0] in FORBIDDEN)
assert not loaded, loaded
print("ok", len({modules!r}))
"""
TIMEOUT_S = 120


def _modules() -> list[str]:
    """Every module of the ``robot`` package (the CLI, the backends, the message definitions)."""
    return ["robot"] + [m.name for m in pkgutil.walk_packages(robot.__path__, prefix="robot.")]


def _run(code: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=TIMEOUT_S)


def test_robot_package_never_imports_torch_onnxruntime_pybullet_or_sim():
    modules = _modules()
    assert {"robot.cli", "robot.backends.rosbridge", "robot.backends.dryrun", "robot.streaming"} <= set(modules)
    assert not [m for m in modules if ".simulated" in m or ".emulator" in m]  # the cell and emulators moved out
    out = _run(SCRIPT.format(forbidden=FORBIDDEN, modules=modules))
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip() == f"ok {len(modules)}"


def test_cli_help_runs_without_them():
    out = _run(
        SCRIPT.format(forbidden=FORBIDDEN, modules=["robot.cli"])
        + "\nfrom robot.cli import build_parser; print(build_parser().format_help())"
    )
    assert out.returncode == 0, out.stderr[-2000:]
    assert "check-calibration" in out.stdout


def test_sim_without_pybullet_names_the_extra_before_asking_the_service():
    """``sim`` itself is installed with the package, PyBullet only with the ``sim`` extra: blocked here, ``--sim``
    stops with the extra's name (no service is listening at port 1, so reaching it would be another error)."""
    argv = ["pick", "--config", str(CONFIGS / "sim_fixed_camera.yaml"), "--service", "127.0.0.1:1", "--sim"]
    code = BLOCK.format(forbidden=SIM_ONLY_MODULES) + f"from robot.cli import main; sys.exit(main({argv!r}))"
    out = _run(code)
    assert out.returncode == EXIT_CONFIG, out.stderr[-2000:]
    assert SIM_EXTRA in out.stderr and "pybullet" in out.stderr
