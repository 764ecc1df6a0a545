"""Exact reference allocations (MILP with PuLP; brute force for tiny worlds).

Outside ``gaca_ros.core`` on purpose: the core is numpy-only, the oracle needs PuLP.
"""

from gaca_ros.oracle.brute_force import solve_brute_force
from gaca_ros.oracle.milp import FORMULATIONS, SOLVERS, OracleResult, solve_optimal

__all__ = ["FORMULATIONS", "SOLVERS", "OracleResult", "solve_brute_force", "solve_optimal"]
