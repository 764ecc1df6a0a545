"""The MILP solvers the oracle can use, in a module without PuLP: the settings every runner
shares validate against it, and robots never load PuLP."""

#: Exact MILP solvers of :func:`gaca_ros.oracle.milp.solve_optimal`; the first is the default.
SOLVERS = ("cbc", "highs")
