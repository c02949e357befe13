"""Typed settings of the robot client (environment ``ROBOT_*``), built in ``main`` and passed in."""

from __future__ import annotations

from pathlib import Path

from pydantic import SecretStr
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
    # Security (docs/ROBOT.md#security): verify the service, identify this robot.  With service_ca_file
    # the client speaks TLS only and refuses a service whose certificate that CA did not sign.
    service_ca_file: Path | None = None  # PEM CA of the service's certificate; None: plaintext (warned)
    client_cert_file: Path | None = None  # PEM certificate of this robot (the service's mutual TLS)
    client_key_file: Path | None = None
    service_name: str = ""  # name to check in the service's certificate; "": the host of `service`
    token: SecretStr | None = None  # bearer token (or token_file); sent only over TLS
    token_file: Path | None = None

    def bearer_token(self) -> str:
        """The token (from ``token`` or the first non-comment line of ``token_file``), "" for none."""
        if self.token is not None:
            return self.token.get_secret_value().strip()
        if self.token_file is None:
            return ""
        lines = [ln.strip() for ln in self.token_file.read_text(encoding="utf-8").splitlines()]
        return next((ln for ln in lines if ln and not ln.startswith("#")), "")
