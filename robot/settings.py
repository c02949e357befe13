"""Typed settings of the robot client (environment ``ROBOT_*``), built in ``main`` and passed in."""

from __future__ import annotations

from pydantic_settings import BaseSettings, SettingsConfigDict

__all__ = ["RobotSettings"]


class RobotSettings(BaseSettings):
    """Defaults for the CLI; every field can be set as ``ROBOT_<NAME>`` or overridden by a flag."""

    model_config = SettingsConfigDict(env_prefix="ROBOT_", extra="ignore")

    service: str = "localhost:50051"
    model: str = "multi"
    top_k: int = 10
    rule: str = ""  # object requests: the service's grasp rule (highest_score | nearest_centroid); "": default
    backend: str = "dry-run"
    rosbridge: str = "localhost:9090"
    ros_master_uri: str | None = None
    detect_timeout_s: float = 5.0
    connect_timeout_s: float = 3.0
    log_level: str = "INFO"
