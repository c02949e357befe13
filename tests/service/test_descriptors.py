"""The file limit raised at start and shared out between HTTP, gRPC and the rest (``service.descriptors``)."""

from __future__ import annotations

import resource
import subprocess
import sys
from pathlib import Path

import pytest

from service.descriptors import budget_for
from service.settings import Settings


def _settings(**overrides) -> Settings:
    return Settings(models_dir=Path("."), **overrides)


def test_the_http_budget_is_what_the_limit_leaves():
    b = budget_for(_settings(fd_reserve=64, grpc_max_connections=128), 1024)
    assert (b.file_limit, b.http, b.grpc, b.reserve) == (1024, 832, 128, 64)
    assert "832 HTTP and 128 gRPC" in b.describe()
    assert budget_for(_settings(connection_budget=500), 1024).http == 500


@pytest.mark.parametrize(("overrides", "limit", "words"), [
    ({}, 150, "leaves 0 descriptors"),
    ({"connection_budget": 900}, 1024, "connection_budget=900 does not fit"),
])
def test_a_budget_that_does_not_fit_is_refused_naming_the_settings(overrides, limit, words):
    with pytest.raises(ValueError, match=words) as info:
        budget_for(_settings(**overrides), limit)
    assert "ulimit -n" in str(info.value)


def test_the_soft_limit_is_raised_to_the_hard_one():
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    if hard != resource.RLIM_INFINITY and hard < 2 * 64:
        pytest.skip(f"the hard limit here ({hard}) is too low to lower the soft one below it")
    low = 64
    code = (f"import resource; resource.setrlimit(resource.RLIMIT_NOFILE, ({low}, resource.getrlimit("
            "resource.RLIMIT_NOFILE)[1])); from service.descriptors import raise_file_limit; "
            "print(raise_file_limit(), resource.getrlimit(resource.RLIMIT_NOFILE)[1])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    raised, hard_after = int(out[0]), int(out[1])
    assert raised > low and (raised == hard_after or hard_after == resource.RLIM_INFINITY)
