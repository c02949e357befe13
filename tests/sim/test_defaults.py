"""sim.defaults as the shell scripts read it: ``python -m sim.defaults NAME``."""

from __future__ import annotations

import subprocess
import sys

from sim import defaults


def test_a_sequence_prints_space_separated(capsys):
    assert defaults.main(["OPENING_SCALES"]) == 0
    assert [float(k) for k in capsys.readouterr().out.split()] == list(defaults.OPENING_SCALES)


def test_a_number_prints_as_the_shell_uses_it(capsys):
    assert defaults.main(["HELDOUT_TOOL_SCENE_START"]) == 0
    assert int(capsys.readouterr().out) == defaults.HELDOUT_TOOL_SCENE_START


def test_only_the_constants_are_named(capsys):
    for argv in (["NO_SUCH"], ["sys"], ["main"], [], ["HELDOUT_SEEDS", "EVAL_OBJECTS"]):
        assert defaults.main(argv) == 2
        assert "HELDOUT_SEEDS" in capsys.readouterr().err


def test_the_shell_scripts_command():
    out = subprocess.run([sys.executable, "-m", "sim.defaults", "HELDOUT_SEEDS"], capture_output=True, text=True,
                         check=True).stdout
    assert tuple(int(s) for s in out.split()) == defaults.HELDOUT_SEEDS
