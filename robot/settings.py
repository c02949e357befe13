"""Typed settings of the robot client: defaults here, environment ``ROBOT_*``, then command-line flags.

``robot.cli.main`` builds one :class:`RobotSettings` (the flags given are mapped onto it by
``robot.cli.settings_from_flags``) and passes it to the command; the gRPC client's settings are derived from
it (:meth:`RobotSettings.stream_settings`), so every default is stated once.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import SecretStr, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from grasp import manifest
from robot.streaming import CONNECT_TIMEOUT_S, DETECT_TIMEOUT_S, InsecureSettings, StreamSettings
from robot.voice import LISTEN_MAX_S, MIN_CONFIDENCE

__all__ = ["RobotSettings"]


class RobotSettings(BaseSettings):
    """Defaults for the CLI; every field can be set as ``ROBOT_<NAME>`` or overridden by a flag."""

    model_config = SettingsConfigDict(env_prefix="ROBOT_", extra="ignore")

    service: str = "localhost:50051"
    # "": the shipped manifest's one default (grasp.manifest.default_alias; "multi-avg": the multi-grasp net averaged
    # over the input's symmetries, 8x dearer); resolved when the settings are built. Without a manifest (a client
    # installed from a wheel) it stays "": the frames name no model and the service answers with its default.
    model: str = ""
    top_k: int = 10
    rule: str = ""  # object requests: the service's grasp rule (highest_score | nearest_centroid); "": default
    backend: str = "dry-run"
    rosbridge: str = "localhost:9090"
    ros_master_uri: str | None = None
    detect_timeout_s: float = DETECT_TIMEOUT_S
    connect_timeout_s: float = CONNECT_TIMEOUT_S
    log_level: str = "INFO"
    # What to pick (robot.selection) and how frames are read and sent
    source: str | None = None  # camera: device index, video file, URL, image directory, "ros" (None: ros)
    select: Literal["best", "nearest", "box", "first"] = "best"
    centroid: tuple[float, float] | None = None  # pixels, for select "nearest"
    box: tuple[float, float, float, float] | None = None  # pixels x0, y0, x1, y1, for select "box"
    label: str | None = None  # take centroid / box from the service's detected object of this label
    min_score: float = 0.0
    use_depth: bool = True  # False: back-project onto the table plane
    scale: float = 0.0  # network px per camera px sent to the service; 0: from the calibration (robot.cli)
    # Spoken commands (robot.voice, the voice extra): the rejection threshold and the microphone's limit
    voice_min_confidence: float = MIN_CONFIDENCE
    listen_max_s: float = LISTEN_MAX_S
    # Security (docs/ROBOT.md#security): verify the service, identify this robot.  With service_ca_file
    # the client speaks TLS only and refuses a service whose certificate that CA did not sign.
    service_ca_file: Path | None = None  # PEM CA of the service's certificate; None: plaintext (warned)
    client_cert_file: Path | None = None  # PEM certificate of this robot (the service's mutual TLS)
    client_key_file: Path | None = None
    service_name: str = ""  # name to check in the service's certificate; "": the host of `service`
    token: SecretStr | None = None  # bearer token (or token_file); sent only over TLS
    token_file: Path | None = None

    @model_validator(mode="after")
    def _manifest_default_model(self) -> RobotSettings:
        if not self.model:
            try:
                self.model = manifest.default_alias()
            except FileNotFoundError:  # an installed client has no model store: the service's own default
                self.model = ""
        return self

    def bearer_token(self) -> str:
        """The token (from ``token`` or the first non-comment line of ``token_file``), "" for none."""
        if self.token is not None:
            return self.token.get_secret_value().strip()
        if self.token_file is None:
            return ""
        lines = [ln.strip() for ln in self.token_file.read_text(encoding="utf-8").splitlines()]
        return next((ln for ln in lines if ln and not ln.startswith("#")), "")

    def stream_settings(self, label: str | None = None) -> StreamSettings:
        """The gRPC client's settings; ``label``: the object asked for (then ``rule`` goes with it)."""
        try:
            token = self.bearer_token()
        except OSError as e:
            raise InsecureSettings(f"token_file {self.token_file}: {e.strerror or e}") from None
        return StreamSettings(
            target=self.service,
            model=self.model,
            top_k=self.top_k,
            min_score=self.min_score,
            object=label or "",
            rule=self.rule if label else "",
            scale=self.scale,
            detect_timeout_s=self.detect_timeout_s,
            connect_timeout_s=self.connect_timeout_s,
            ca_file=str(self.service_ca_file or ""),
            cert_file=str(self.client_cert_file or ""),
            key_file=str(self.client_key_file or ""),
            server_name=self.service_name,
            token=token,
        )
