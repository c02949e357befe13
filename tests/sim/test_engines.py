"""sim.engines: the same per-scene work on local processes and on a local Ray instance gives the same files."""

from __future__ import annotations

import json
import sys

import pytest

from sim.cli import main
from sim.engines import EngineError, imap_unordered
from sim.generate import GenerateConfig, generate

CFG = GenerateConfig(scenes=3, min_objects=1, max_objects=3, n_antipodal=2, n_random=1, seed=7)


def _files(folder) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.glob("pcd*"))}


@pytest.fixture(scope="module")
def local_dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("local")
    generate(CFG, out, workers=1, progress=False)
    return out


@pytest.fixture(scope="module")
def ray_instance():
    ray = pytest.importorskip("ray", reason="ray is not installed (pip install '.[cluster]')")
    try:
        ray.init(num_cpus=1, log_to_driver=False, include_dashboard=False)
    except Exception:  # Ray raises a bare Exception when its node times out starting up: once more
        ray.shutdown()
        ray.init(num_cpus=1, log_to_driver=False, include_dashboard=False)
    yield ray
    ray.shutdown()


def test_ray_writes_the_same_files_as_local(ray_instance, local_dataset, tmp_path, capsys):
    out = tmp_path / "ray"
    summary = generate(CFG, out, progress=True, engine="ray")
    assert summary["this_run"]["engine"] == "ray" and summary["this_run"]["scenes"] == 3
    assert "sim generate (ray)" in capsys.readouterr().err  # the progress bar
    local, remote = _files(local_dataset), _files(out)
    assert len(local) == 18 and remote == local  # byte for byte: images, depth, labels, specs, trials
    assert json.loads((out / "summary.json").read_text())["trials"] == summary["trials"] > 0


def test_ray_resumes_complete_scenes(ray_instance, local_dataset, tmp_path):
    out = tmp_path / "resume"
    generate(CFG, out, progress=False, engine="ray")
    (out / "pcd100001cpos.txt").unlink()  # scene 1 incomplete
    before = {p.name: p.stat().st_mtime_ns for p in out.glob("pcd10000[02]*")}
    summary = generate(CFG, out, progress=False, engine="ray")
    assert summary["this_run"]["scenes"] == 1
    assert {p.name: p.stat().st_mtime_ns for p in out.glob("pcd10000[02]*")} == before
    assert _files(out) == _files(local_dataset)
    assert "this_run" not in generate(CFG, out, progress=False, engine="ray")  # nothing left to do


def test_the_cli_runs_on_ray(ray_instance, local_dataset, tmp_path, capsys):
    out = tmp_path / "cli"
    args = ["--scenes", "3", "--min-objects", "1", "--max-objects", "3", "--antipodal", "2", "--random", "1",
            "--seed", "7", "--quiet"]
    assert main(["generate", "--out", str(out), "--engine", "ray", "--workers", "1", *args]) == 0
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1])["this_run"]["engine"] == "ray"
    assert _files(out) == _files(local_dataset)


def test_without_ray_the_engine_says_what_to_install(monkeypatch, tmp_path, capsys):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray raises ImportError
    with pytest.raises(EngineError, match="cluster"):
        list(imap_unordered(abs, [1, 2], "ray"))
    code = main(["generate", "--out", str(tmp_path / "x"), "--scenes", "1", "--engine", "ray", "--quiet"])
    assert code == 2 and "pip install" in capsys.readouterr().err


def test_engine_arguments_are_checked():
    assert sorted(imap_unordered(abs, [-3, 1, -2], "local", workers=2)) == [1, 2, 3]
    with pytest.raises(ValueError, match="engine"):
        imap_unordered(abs, [1], "spark")
    with pytest.raises(ValueError, match="at least 1"):
        imap_unordered(abs, [1], "local", workers=0)
    with pytest.raises(ValueError, match="at least 1"):
        generate(CFG, "unused", workers=0)
