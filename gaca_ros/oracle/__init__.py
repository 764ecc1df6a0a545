"""Exact reference allocations (MILP with PuLP; brute force for tiny worlds).

Outside ``gaca_ros.core`` on purpose: the core is numpy-only, the oracle needs PuLP. The
names below load their module (and PuLP) when first used, so ``oracle.solvers`` is light.
"""

from importlib import import_module
from typing import Any

from gaca_ros.oracle.solvers import SOLVERS

_LAZY = {"FORMULATIONS": "milp", "OracleResult": "milp", "solve_optimal": "milp",
         "solve_brute_force": "brute_force"}

__all__ = ["FORMULATIONS", "SOLVERS", "OracleResult", "solve_brute_force", "solve_optimal"]


def __getattr__(name: str) -> Any:
    if name not in _LAZY:
        raise AttributeError(f"module 'gaca_ros.oracle' has no attribute {name!r}")
    return getattr(import_module(f"gaca_ros.oracle.{_LAZY[name]}"), name)
