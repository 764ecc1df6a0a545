"""Memory a fleet process gives back after an oversized message (issue 12, case 9).

A robot dropped a 20 MB state as ``size`` and stayed ~60 MB larger for good
(``scripts/bench_oversized.py --mb 20 --count 3``: 79 -> 137 MB). ``/proc/PID/smaps``
showed two holders, neither of them Python objects:

* **glibc's dynamic mmap threshold** (+39 MB in ``[heap]``). The first 20 MB buffer is
  ``mmap``-ed and unmapped when freed, which raises the threshold to 20 MB and the trim
  threshold to 40 MB; the next ones come from the main heap, and 40 MB of free heap top is
  not above the trim threshold, so it is kept. A fixed ``MALLOC_MMAP_THRESHOLD_`` turns the
  adjustment off: buffers of 1 MB or more are mapped and unmapped every time.
* **Fast DDS's reader payload pool** (one live 19 MiB mapping). rmw_fastrtps gives readers a
  ``PREALLOCATED_WITH_REALLOC`` history, whose pool keeps the largest payload it ever grew
  to. The profile ``fastdds_memory.xml`` (read with ``RMW_FASTRTPS_USE_QOS_FROM_XML=1``)
  makes readers ``DYNAMIC``: a payload is freed when its sample is taken.

Either alone leaves most of it (+21 MB, +78 MB); both together bring the robot back within
1 MB. The variables go into every fleet process's environment (:func:`memory_env`, used by
``netns.dds_env``) unless the operator configures malloc or Fast DDS's XML already.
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
