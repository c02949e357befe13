"""Robot settings: the default model comes from the models' manifest, flags and ROBOT_MODEL override it."""

from __future__ import annotations

from grasp import manifest
from robot.settings import RobotSettings


def test_the_default_model_is_the_manifests_one_default(monkeypatch):
    monkeypatch.delenv("ROBOT_MODEL", raising=False)
    assert RobotSettings().model == manifest.load().default == "multi"
    assert RobotSettings().stream_settings().model == "multi"  # what the gRPC client asks the service for
    assert RobotSettings(model="multi-avg").stream_settings().model == "multi-avg"  # the other net, by name


def test_a_given_model_overrides_the_default_without_a_manifest(monkeypatch, tmp_path):
    monkeypatch.setattr(manifest, "SHIPPED_MODELS_DIR", tmp_path)  # an installed client: no models/ beside it
    monkeypatch.setenv("ROBOT_MODEL", "single")
    assert RobotSettings().model == "single"
    assert RobotSettings(model="multi").model == "multi"
    monkeypatch.delenv("ROBOT_MODEL")
    # Nothing given and no store: the frames name no model, so the service answers with its own default.
    assert RobotSettings().model == "" and RobotSettings().stream_settings().model == ""
