"""``python -m service`` / ``grasp-service``: HTTP and gRPC in one process.

Every option is also a ``GRASP_*`` environment variable (see ``service.settings``);
command-line values win.
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

from pydantic import ValidationError

from grasp.onnx_contract import ProviderError
from service.app import Service
from service.settings import Settings

EXIT_BAD_CONFIG = 2
MS = 1000.0
DESCRIPTION = "The grasp-detection service: HTTP and gRPC in one process (settings also from GRASP_* variables)."
LOG_FORMAT = "%(asctime)s %(levelname)s %(name)s: %(message)s"


def parse_args(argv: list[str] | None) -> dict:
    """Command-line overrides of the settings (only the options given)."""
    fields = Settings.model_fields
    parser = argparse.ArgumentParser(prog="grasp-service", description=DESCRIPTION)
    parser.add_argument("--http-port", type=int, help=f"HTTP port (default {fields['http_port'].default})")
    parser.add_argument("--grpc-port", type=int, help=f"gRPC port (default {fields['grpc_port'].default})")
    parser.add_argument("--models", type=Path, dest="models_dir",
                        help=f"folder of ONNX models (default {fields['models_dir'].default})")
    parser.add_argument("--host", help=f"bind address (default {fields['host'].default})")
    parser.add_argument("--log-level", help=f"logging level (default {fields['log_level'].default})")
    return {k: v for k, v in vars(parser.parse_args(argv)).items() if v is not None}


def describe(err: ValidationError) -> str:
    """One line per problem, without the input values (they may hold an access token)."""
    return "\n".join(f"  {'.'.join(map(str, e['loc'])) or 'settings'}: {e['msg']}"
                     for e in err.errors(include_url=False, include_input=False))


def main(argv: list[str] | None = None) -> int:
    overrides = parse_args(argv)
    try:
        settings = Settings(**overrides)
    except ValidationError as e:
        print(f"grasp-service: bad settings:\n{describe(e)}")
        return EXIT_BAD_CONFIG
    logging.basicConfig(level=settings.log_level.upper(), format=LOG_FORMAT)
    log = logging.getLogger("service")
    try:
        service = Service(settings)
    except (OSError, ValueError) as e:  # a missing models folder or certificate, a bad token file
        log.error("cannot start: %s", e)
        return EXIT_BAD_CONFIG
    sys.setswitchinterval(settings.gil_switch_interval_ms / MS)
    try:
        service.serve()
    except OSError as e:  # a port in use, an address not on this machine
        log.error("cannot serve: %s", e)
        return EXIT_BAD_CONFIG
    except ProviderError as e:  # onnxruntime built a session on another provider than asked
        log.error("cannot start: %s", e)
        return EXIT_BAD_CONFIG
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
