"""gaca_ros: decentralised multi-robot task allocation (GACA, CBBA) with ROS 2 nodes.

The library in five names (docs/library.md)::

    from gaca_ros import RunSettings, make_world, solve
    result = solve(make_world([[0, 0]], [[1, 1]]), "gaca", RunSettings(refine=True))

The layers behind it (core, service, wire, lab, viz, ros, cli) are in docs/architecture.md.
"""

from gaca_ros.core.simulator import RunResult
from gaca_ros.core.world import World, load_worlds, make_world
from gaca_ros.service import InputError, RunSettings, run_label, solve

__version__ = "0.1.0"

__all__ = ["InputError", "RunResult", "RunSettings", "World", "load_worlds", "make_world",
           "run_label", "solve"]
