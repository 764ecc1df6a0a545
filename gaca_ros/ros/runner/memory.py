"""Memory a fleet process gives back after an oversized message (issue 12, case 9).

A robot dropped a 20 MB state as ``size`` and stayed ~60 MB larger for good
(``scripts/bench_oversized.py --mb 20 --count 3``: 79 -> 137 MB). ``/proc/PID/smaps``
showed two holders, neither of them Python objects; both are undone by settings that
every fleet process gets in its environment and every node gives itself at start
(:func:`configure_process`).
More (design notes, measurements): docs/modules.md, ``gaca_ros.ros.runner.memory``.
"""

from __future__ import annotations

import ctypes
import os
from pathlib import Path
from typing import Mapping, MutableMapping

#: The Fast DDS profile of fleet processes (readers free payloads once taken).
PROFILE = Path(__file__).with_name("fastdds_memory.xml")
#: Allocations from this size up are mmap-ed and returned when freed (bytes).
MMAP_THRESHOLD = 1 << 20
#: Variables by which an operator configures Fast DDS through XML; any one set, ours is not.
_FASTDDS_XML = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE",
                "RMW_FASTRTPS_USE_QOS_FROM_XML")
#: glibc's ``mallopt`` parameter for the mmap threshold (``M_MMAP_THRESHOLD``, malloc.h).
_M_MMAP_THRESHOLD = -3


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


def configure_process(environ: MutableMapping[str, str] = os.environ) -> dict[str, str]:
    """Give this node process the settings of :func:`memory_env` itself, before
    ``rclpy.init`` creates its DDS participant: a node started by ``ros2 run`` or
    ``ros2 launch`` from a plain shell had none and kept +40 MB after three 20 MB states.

    Fast DDS and rmw_fastrtps read their variables when the participant is made, so they
    are set in ``environ``; glibc read ``MALLOC_MMAP_THRESHOLD_`` when the process began, so
    the threshold is set with ``mallopt`` (which, like the variable, turns the dynamic
    adjustment off) and the variable is set for the processes this one starts. Returns what
    it set (nothing the operator decided already).
    """
    extra = memory_env(environ)
    threshold = extra.get("MALLOC_MMAP_THRESHOLD_")
    if threshold is not None and not _set_mmap_threshold(int(threshold)):
        del extra["MALLOC_MMAP_THRESHOLD_"]  # not glibc: its variable means nothing here
    environ.update(extra)
    return extra


def _set_mmap_threshold(size: int) -> bool:
    """``mallopt(M_MMAP_THRESHOLD, size)`` in this process; False where there is none."""
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return False
    return bool(mallopt(_M_MMAP_THRESHOLD, size))
