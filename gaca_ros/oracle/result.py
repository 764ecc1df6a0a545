"""What the oracles answer (:class:`OracleResult`), shared by the paper's MILP
(``oracle.milp``), the heterogeneous one (``oracle.hetero_milp``) and brute force, and the
one HiGHS start-up they share."""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass
from functools import cache

from gaca_ros.core.simulator import RunResult


@dataclass
class OracleResult:
    """The oracle's answer for one world.

    ``gap`` is ``(cost - lower_bound) / cost`` (0 when proved optimal or when cost is 0).
    ``cut_rounds`` counts master re-solves caused by DFJ cuts; ``arcs`` is the number of arc
    variables left in the master after pruning.
    """

    name: str
    cost: float
    routes: list[list[int]]
    optimal: bool
    gap: float
    seconds: float
    solver: str
    formulation: str
    cut_rounds: int
    lower_bound: float
    arcs: int

    def as_run(self) -> RunResult:
        """The ``gaca solve`` line; always converged: an oracle result is a valid allocation."""
        return RunResult(self.name, "milp", self.cost, self.routes, iterations=None,
                         converged=True, seconds=self.seconds,
                         extra={"optimal": self.optimal, "gap": self.gap})



@cache
def swallow_highs_banner() -> None:
    """Make the process's first HiGHS object with stdout (fd 1) pointed at /dev/null.

    HiGHS prints a banner from C++ when the first ``Highs`` object of a process is built,
    before PuLP can set ``output_flag=False``; later objects print nothing.
    """
    import highspy

    sys.stdout.flush()
    saved = os.dup(1)
    try:
        with open(os.devnull, "wb") as null:
            os.dup2(null.fileno(), 1)
            highspy.Highs()
    finally:
        os.dup2(saved, 1)
        os.close(saved)
