"""The process's file limit and how its descriptors are shared out between the listeners.

Every connection costs a descriptor.  A process at its file limit cannot accept, open a model file or
answer a probe, so the HTTP connections are held to a budget (``service.connections``) and the gRPC
ones to ``grpc_max_connections``, both below the limit, with ``fd_reserve`` kept back for the rest.
"""

from __future__ import annotations

import logging
import resource
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from service.settings import Settings

NR_OPEN = Path("/proc/sys/fs/nr_open")  # Linux: the most a soft limit may be raised to
log = logging.getLogger("service")


def raise_file_limit() -> int:
    """Raise the soft ``RLIMIT_NOFILE`` to the hard limit where allowed; the soft limit in force after."""
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    target = hard
    if hard == resource.RLIM_INFINITY:
        target = int(NR_OPEN.read_text()) if NR_OPEN.exists() else soft
    if soft != resource.RLIM_INFINITY and soft < target:
        try:
            resource.setrlimit(resource.RLIMIT_NOFILE, (target, hard))
        except (ValueError, OSError) as e:  # a sandbox may refuse; the budget then follows the soft limit
            log.warning("could not raise the open-file limit from %d to %d: %s", soft, target, e)
    return resource.getrlimit(resource.RLIMIT_NOFILE)[0]


def file_limit_setter(limit: int | None) -> Callable[[], None]:
    """A ``preexec_fn`` that starts a child (a service under test or benchmark) with ``ulimit -n limit``, soft and
    hard; None: the parent's limit."""

    def set_limit() -> None:
        if limit is not None:
            resource.setrlimit(resource.RLIMIT_NOFILE, (limit, limit))

    return set_limit


@dataclass(frozen=True)
class Budget:
    """Descriptors per use: HTTP connections, gRPC connections, and the rest of the process."""

    file_limit: int
    http: int
    grpc: int
    reserve: int

    def describe(self) -> str:
        return (f"open-file limit {self.file_limit}: up to {self.http} HTTP and {self.grpc} gRPC connections, "
                f"{self.reserve} descriptors kept for the rest")


def budget_for(settings: Settings, file_limit: int) -> Budget:
    """The shares of ``file_limit``; ValueError naming the setting when they do not fit."""
    room = file_limit - settings.fd_reserve - settings.grpc_max_connections
    http = settings.connection_budget if settings.connection_budget is not None else room
    if http < 1 or http > room:
        raise ValueError(f"the open-file limit {file_limit} leaves {max(room, 0)} descriptors for HTTP connections "
                         f"after fd_reserve={settings.fd_reserve} and grpc_max_connections="
                         f"{settings.grpc_max_connections}"
                         + (f"; connection_budget={http} does not fit" if settings.connection_budget else "")
                         + ": raise `ulimit -n` or lower those settings")
    return Budget(file_limit, http, settings.grpc_max_connections, settings.fd_reserve)
