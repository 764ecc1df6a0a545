"""Memory a fleet process gives back after an oversized message (issue 12, case 9).

A robot dropped a 20 MB state as ``size`` and stayed ~60 MB larger for good
(``scripts/bench_oversized.py --mb 20 --count 3``: 79 -> 137 MB). ``/proc/PID/smaps``
showed two holders, neither of them Python objects:

More (design notes, measurements): docs/modules.md, ``gaca_ros.ros.runner.memory``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Mapping

#: The Fast DDS profile of fleet processes (readers free payloads once taken).
PROFILE = Path(__file__).with_name("fastdds_memory.xml")
#: Allocations from this size up are mmap-ed and returned when freed (bytes).
MMAP_THRESHOLD = 1 << 20
#: Variables by which an operator configures Fast DDS through XML; any one set, ours is not.
_FASTDDS_XML = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE",
                "RMW_FASTRTPS_USE_QOS_FROM_XML")


def memory_env(env: Mapping[str, str]) -> dict[str, str]:
    """The variables to add to a fleet process's environment ``env`` so that memory
    returns after an oversized message; none that ``env`` already decides."""
    extra = {}
    if "MALLOC_MMAP_THRESHOLD_" not in env:
        extra["MALLOC_MMAP_THRESHOLD_"] = str(MMAP_THRESHOLD)
    if not any(name in env for name in _FASTDDS_XML):
        extra.update({"FASTRTPS_DEFAULT_PROFILES_FILE": str(PROFILE),
                      "RMW_FASTRTPS_USE_QOS_FROM_XML": "1"})
    return extra
