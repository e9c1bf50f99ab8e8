"""Keep every fl-swarm run on this machine and on a DDS domain no other run is using.

Tests, benchmarks and the launcher call :func:`isolate_ros_environment` before any ROS process
starts. Discovery is limited to localhost, and a ROS domain id is claimed with an advisory file
lock that lives as long as the claiming process, so parallel runs never cross-talk.
"""

from __future__ import annotations

import fcntl
import os
import random
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import IO

# Domain ids whose DDS ports stay valid on Linux (port = 7400 + 250 * id + offset < 65536).
# 0 is everyone's default and 1-9 are popular by hand, so runs start above them.
FIRST_DOMAIN_ID = 10
LAST_DOMAIN_ID = 232
LOCK_DIR = Path(tempfile.gettempdir()) / "fl_swarm_domain_locks"


class NoFreeDomainError(RuntimeError):
    """Every ROS domain id in the allowed range is claimed by another live run."""


@dataclass
class DomainClaim:
    """A claimed ROS domain id; the claim ends when :meth:`release` runs or the process dies."""

    domain_id: int
    _lock_file: IO[str]

    def release(self) -> None:
        if not self._lock_file.closed:
            fcntl.flock(self._lock_file, fcntl.LOCK_UN)
            self._lock_file.close()


def claim_free_domain_id(rng: random.Random | None = None) -> DomainClaim:
    """Claim a ROS domain id that no other process holds, trying ids in random order."""
    LOCK_DIR.mkdir(parents=True, exist_ok=True)
    candidates = list(range(FIRST_DOMAIN_ID, LAST_DOMAIN_ID + 1))
    (rng or random.Random()).shuffle(candidates)
    for domain_id in candidates:
        lock_file = open(LOCK_DIR / f"{domain_id}.lock", "w")  # noqa: SIM115 - held open on purpose
        try:
            fcntl.flock(lock_file, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            lock_file.close()
            continue
        lock_file.write(f"{os.getpid()}\n")
        lock_file.flush()
        return DomainClaim(domain_id=domain_id, _lock_file=lock_file)
    raise NoFreeDomainError(
        f"all ROS domain ids {FIRST_DOMAIN_ID}-{LAST_DOMAIN_ID} are claimed (locks in {LOCK_DIR})"
    )


def localhost_ros_environment(domain_id: int) -> dict[str, str]:
    """The environment variables that confine ROS 2 traffic to this machine and one domain."""
    return {
        "ROS_DOMAIN_ID": str(domain_id),
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
        "RMW_IMPLEMENTATION": "rmw_fastrtps_cpp",
    }


def isolate_ros_environment(rng: random.Random | None = None) -> DomainClaim:
    """Claim a free domain and export the localhost-only settings into ``os.environ``.

    Child processes inherit the settings; keep the returned claim alive for the run's lifetime.
    """
    claim = claim_free_domain_id(rng)
    os.environ.update(localhost_ros_environment(claim.domain_id))
    return claim
