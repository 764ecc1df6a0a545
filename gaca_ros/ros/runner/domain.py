"""``ROS_DOMAIN_ID`` leases: concurrent fleets and test sessions on one machine never meet.

Fast DDS shared-memory transport pairs participants by domain across network namespaces,
so every run takes a domain id of its own, held by a lock file, even inside a namespace.
"""

from __future__ import annotations

import fcntl
import os
import tempfile
from pathlib import Path

from gaca_ros.ros.runner.spec import FleetError

#: Domain ids leased to runs; 0 (everyone's default) is never used.
DOMAIN_RANGE = range(30, 102)
#: Where the domain lock files live (shared by every network namespace of the machine).
LOCK_DIR = Path(tempfile.gettempdir()) / "gaca_ros-domains"


class DomainLease:
    """Holds one ``ROS_DOMAIN_ID`` from :data:`DOMAIN_RANGE` until closed.

    A lock file per id (``flock``) makes concurrent test runs and experiments on one
    machine pick different ids; a crashed holder's lock is released by the kernel.
    """

    def __init__(self) -> None:
        LOCK_DIR.mkdir(parents=True, exist_ok=True)
        start = os.getpid() % len(DOMAIN_RANGE)  # spread concurrent runs over the range
        for offset in range(len(DOMAIN_RANGE)):
            domain = DOMAIN_RANGE[(start + offset) % len(DOMAIN_RANGE)]
            fh = open(LOCK_DIR / f"{domain}.lock", "w")
            try:
                fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                fh.close()
                continue
            self.domain_id, self._fh = domain, fh
            return
        raise FleetError(f"every ROS domain id in {DOMAIN_RANGE.start}.."
                         f"{DOMAIN_RANGE.stop - 1} is leased (see {LOCK_DIR})")

    def close(self) -> None:
        self._fh.close()

    def __enter__(self) -> DomainLease:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()
