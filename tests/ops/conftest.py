"""Fixtures of the operations tests: one real service subprocess shared by the load, Locust and Prometheus tests.

It runs the shipped models (``models/manifest.json``) when they are there, otherwise untrained
stand-ins with the same contract.  Its engine micro-batches (one session, batches
of up to ``MAX_BATCH``) so that the batch-size panel has something to show.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from ops_testlib import SERVICE_ENV, ServiceProcess, service_process

from grasp import manifest


@pytest.fixture(scope="session")
def ops_models_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    shipped = manifest.SHIPPED_MODELS_DIR
    if manifest.has_manifest(shipped):
        return shipped
    from service.standin import write_standin_models

    out = tmp_path_factory.mktemp("ops-models")
    write_standin_models(out)
    return out


@pytest.fixture(scope="session")
def ops_service(ops_models_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> Iterator[ServiceProcess]:
    """``python -m service`` on free loopback ports, stopped (SIGTERM) at the end of the session."""
    log = tmp_path_factory.mktemp("ops-service") / "service.log"
    with service_process(ops_models_dir, log, SERVICE_ENV) as svc:
        yield svc
    assert svc.process.proc.returncode == 0, f"the service did not stop cleanly:\n{svc.process.log_tail()}"
