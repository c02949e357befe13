"""Settings: defaults, GRASP_* environment, command-line overrides, the models folder."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from pydantic import ValidationError

from grasp import manifest
from service.__main__ import parse_args
from service.settings import DEFAULT_MODELS_DIR, GPU_ENGINE_DEFAULTS, Settings

REPO = Path(__file__).resolve().parents[2]


def test_defaults(monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)  # the default models folder does not depend on the CWD
    s = Settings()
    assert (s.http_port, s.grpc_port) == (8000, 50051)
    assert s.models_dir == DEFAULT_MODELS_DIR == REPO / "models"


def test_the_default_model_comes_from_the_manifest(monkeypatch, tmp_path):
    monkeypatch.delenv("GRASP_DEFAULT_MODEL", raising=False)
    assert Settings().default_model == manifest.load().default == "multi"
    assert Settings(models_dir=tmp_path).default_model == "multi"  # no manifest there: the shipped one's
    store = tmp_path / "store"  # a store of its own, whose default is "single"
    store.mkdir()
    (store / "singlegrasp-v3.onnx").write_bytes(b"")
    single = manifest.Entry("singlegrasp-v3", "single-grasp", "single", "singlegrasp-v3.onnx", "3",
                            "recipes/singlegrasp.yaml", "abc123")
    own = manifest.Manifest(store, (single,), "single")
    (store / manifest.MANIFEST_NAME).write_text(json.dumps(own.to_json()))
    assert Settings(models_dir=store).default_model == "single"  # the folder's own manifest
    assert Settings(models_dir=store, default_model="multi-avg").default_model == "multi-avg"
    monkeypatch.setattr(manifest, "SHIPPED_MODELS_DIR", tmp_path / "none")  # an install without models/
    with pytest.raises(ValidationError, match=r"default_model is not set \(GRASP_DEFAULT_MODEL\)"):
        Settings(models_dir=tmp_path)


def test_environment_and_command_line(monkeypatch):
    monkeypatch.setenv("GRASP_HTTP_PORT", "9001")
    monkeypatch.setenv("GRASP_SESSIONS", "3")
    assert Settings().http_port == 9001 and Settings().sessions == 3
    overrides = parse_args(["--http-port", "9002", "--grpc-port", "9003", "--models", "/m"])
    s = Settings(**overrides)
    assert (s.http_port, s.grpc_port, s.models_dir, s.sessions) == (9002, 9003, Path("/m"), 3)
    assert parse_args([]) == {}


def test_bad_values_are_refused(monkeypatch):
    monkeypatch.setenv("GRASP_QUEUE_SIZE", "0")
    with pytest.raises(ValidationError, match="queue_size"):
        Settings()


def test_a_gpu_provider_brings_gpu_engine_defaults_unless_they_are_set(monkeypatch):
    cpu = Settings()
    assert (cpu.provider, cpu.precision, cpu.io_binding, cpu.postprocess) == ("cpu", "fp32", False, "worker")
    assert cpu.max_batch == 1  # the CPU defaults stay what docs/SERVICE.md measured
    monkeypatch.setenv("GRASP_PROVIDER", "tensorrt")
    monkeypatch.setenv("GRASP_MAX_BATCH", "16")
    gpu = Settings(precision="fp16")
    assert (gpu.provider, gpu.precision, gpu.max_batch) == ("tensorrt", "fp16", 16)  # set: kept
    for name, value in GPU_ENGINE_DEFAULTS.items():
        if name != "max_batch":
            assert getattr(gpu, name) == value, name
    with pytest.raises(ValidationError, match="provider"):
        Settings(provider="rocm")
    with pytest.raises(ValidationError, match="precision"):
        Settings(precision="int8")
