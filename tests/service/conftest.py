"""Fixtures for the service tests: models, real servers on loopback, Cornell images.

The tests run on the shipped ``models/*.onnx`` when both are there, otherwise on
untrained stand-ins written by :mod:`service.standin` (same contract).  Tests that
need a model of known cost (overload, deadlines, draining) use a deliberately slow
stand-in.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
from service_testlib import Running, make_settings, running

from grasp import manifest
from service.standin import StandinConfig, write_standin_models

REPO = Path(__file__).resolve().parents[2]
SHIPPED_MODELS = manifest.SHIPPED_MODELS_DIR
CORNELL = REPO.parent / "shared" / "data" / "cornell-crops"
# About 40 ms per image on one thread here: slow enough to fill a queue from one test client.
SLOW_STANDIN = StandinConfig(width=64, depth=3)
N_CORNELL = 4


@pytest.fixture(scope="session")
def models_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The shipped models when their manifest is there, else untrained stand-ins."""
    if manifest.has_manifest(SHIPPED_MODELS):
        return SHIPPED_MODELS
    out = tmp_path_factory.mktemp("standin-models")
    write_standin_models(out)
    return out


@pytest.fixture(scope="session")
def slow_models_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("slow-models")
    write_standin_models(out, SLOW_STANDIN)
    return out


@pytest.fixture(scope="session")
def svc(models_dir: Path) -> Iterator[Running]:
    """The shared service on the test models with default engine settings."""
    with running(make_settings(models_dir)) as run:
        yield run


@pytest.fixture()
def http(svc: Running) -> Iterator[httpx.Client]:
    with httpx.Client(base_url=svc.url, timeout=30) as client:
        yield client


@pytest.fixture(scope="session")
def cornell_images() -> list[Path]:
    """A few real Cornell crops (224x224 JPEG, at the training scale: send with scale=1)."""
    if not CORNELL.is_dir():
        pytest.skip(f"Cornell crops not found at {CORNELL} (the shared data folder beside the repo)")
    paths = sorted(CORNELL.glob("pcd*r.jpg"))
    if not paths:
        pytest.skip(f"no pcd*r.jpg images in {CORNELL}")
    step = max(1, len(paths) // N_CORNELL)
    return paths[::step][:N_CORNELL]


