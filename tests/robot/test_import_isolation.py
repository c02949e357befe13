"""The robot client imports neither torch nor onnxruntime (checked in a fresh interpreter)."""

from __future__ import annotations

import pkgutil
import subprocess
import sys

import robot

FORBIDDEN = ("torch", "onnxruntime")
# a meta-path hook makes any attempt fail loudly, and sys.modules is checked afterwards
SCRIPT = """
import importlib, importlib.abc, sys
FORBIDDEN = {forbidden!r}
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in FORBIDDEN:
            raise ImportError(f"robot client imported {{name}}")
sys.meta_path.insert(0, Block())
for mod in {modules!r}:
    importlib.import_module(mod)
loaded = sorted(m for m in sys.modules if m.split(".")[0] in FORBIDDEN)
assert not loaded, loaded
print("ok", len({modules!r}))
"""


def _modules() -> list[str]:
    """Every module of the ``robot`` package (backends, emulators and the simulator included)."""
    return ["robot"] + [m.name for m in pkgutil.walk_packages(robot.__path__, prefix="robot.")]


def test_robot_package_never_imports_torch_or_onnxruntime():
    modules = _modules()
    assert "robot.cli" in modules and "robot.simulated.world" in modules and "robot.backends.rosbridge" in modules
    out = subprocess.run(
        [sys.executable, "-c", SCRIPT.format(forbidden=FORBIDDEN, modules=modules)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip() == f"ok {len(modules)}"


def test_cli_help_runs_without_them():
    out = subprocess.run(
        [
            sys.executable,
            "-c",
            SCRIPT.format(forbidden=FORBIDDEN, modules=["robot.cli"])
            + "\nfrom robot.cli import build_parser; build_parser().format_help()",
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 0, out.stderr[-2000:]
