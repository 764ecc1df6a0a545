"""Running one world: the settings every runner shares, the labels runs are known by, and
the one function that allocates a world under a label.

``gaca solve``, the in-process experiment runner, the coordinator's campaign and the ROS
fleet runner all allocate worlds the same way; this module is that one way, below the
command line, so none of them has to build an argparse namespace to learn a default.

A *label* names what ran, as records, plots and the command line spell it: a decentralized
allocator of ``core.algorithms`` (``gaca``, ``cbba-minsum``, ``cbba-discounted``), with
``+exchange`` when a decentralized exchange phase follows the auction and ``+refine`` when
every robot reorders its own route afterwards; or a centralized reference solver of
:data:`CENTRALIZED` (``milp``, the exact oracle), which takes no suffix.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace
from typing import Any, Callable, NamedTuple, Sequence

from gaca_ros.core.algorithms import descriptor, registry
from gaca_ros.core.cbba.agent import SCORES as CBBA_SCORES
from gaca_ros.core.simulator import RunResult, check_probability, simulate
from gaca_ros.core.topology import check_topology
from gaca_ros.core.world import World, make_world
from gaca_ros.oracle.solvers import SOLVERS

#: Label (and algorithm name) of the exact MILP oracle, which supplies every world's optimum.
ORACLE_LABEL = "milp"
#: Label suffix of runs followed by the decentralized exchange phase.
EXCHANGE_SUFFIX = "+exchange"
#: Label suffix of runs whose routes were locally reordered after convergence.
REFINE_SUFFIX = "+refine"


class InputError(ValueError):
    """Bad input found while validating it (a setting, a label, a file).

    The command line prints it as one line and exits 2; any other exception is a bug and
    surfaces with its traceback.
    """


@dataclass(frozen=True)
class RunSettings:
    """How one world is allocated; the defaults are the command line's defaults.

    Frozen and validated on construction, so a bad value is refused once, where it is made,
    and the small picklable object can be handed to worker processes as it is.
    """

    topology: str = "full"
    loss: float = 0.0
    delay: float = 0.0
    seed: int = 0
    max_rounds: int | None = None
    refine: bool = False
    exchange: bool = False
    cbba_score: str = "minsum"
    solver: str = "cbc"
    time_limit: float = 60.0

    def __post_init__(self) -> None:
        try:  # the core's own checks, so simulator and settings refuse the same values
            check_probability("loss", self.loss)
            check_probability("delay", self.delay)
            check_topology(self.topology)
        except ValueError as exc:
            raise InputError(str(exc)) from None
        if self.cbba_score not in CBBA_SCORES:
            raise InputError(f"unknown CBBA score '{self.cbba_score}'; choose from "
                             f"{', '.join(CBBA_SCORES)}")
        if self.solver not in SOLVERS:
            raise InputError(f"unknown solver '{self.solver}'; choose from "
                             f"{', '.join(SOLVERS)}")
        if self.max_rounds is not None and self.max_rounds < 1:
            raise InputError(f"max_rounds must be at least 1, got {self.max_rounds}")
        if not self.time_limit > 0.0:
            raise InputError(f"time_limit must be positive, got {self.time_limit!r}")

    def with_(self, **changes: Any) -> RunSettings:
        """A copy with ``changes`` applied and validated again."""
        unknown = set(changes) - {f.name for f in fields(self)}
        if unknown:
            raise TypeError(f"unknown run setting(s): {', '.join(sorted(unknown))}")
        return replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


# -- centralized reference solvers ------------------------------------------------------------

#: A centralized solver: the whole world in, one allocation out, under the run settings.
CentralizedSolver = Callable[[World, RunSettings], RunResult]


def _solve_milp(world: World, settings: RunSettings) -> RunResult:
    # Imported here: the oracle needs PuLP, which robots and the core never load.
    from gaca_ros.oracle import solve_optimal

    return solve_optimal(world, solver=settings.solver, time_limit=settings.time_limit).as_run()


def _solve_pyvrp(world: World, settings: RunSettings) -> RunResult:
    # PyVRP's hybrid genetic search: a centralized heuristic reference, never a proof.
    from gaca_ros.oracle.pyvrp_solver import solve_pyvrp

    run = solve_pyvrp(world, time_limit=settings.time_limit, seed=settings.seed)
    run.extra["centralized"] = True
    return run


#: label -> solver. Adding a centralized reference is one entry; its label takes no suffix.
CENTRALIZED: dict[str, CentralizedSolver] = {ORACLE_LABEL: _solve_milp, "pyvrp": _solve_pyvrp}


# -- labels -----------------------------------------------------------------------------------

class LabelParts(NamedTuple):
    """What a label says: the algorithm, and for decentralized ones how it runs."""

    algorithm: str
    refine: bool = False
    score: str | None = None
    exchange: bool = False


def algorithm_label(algorithm: str, refine: bool = False, cbba_score: str | None = None,
                    exchange: bool = False) -> str:
    """The label records and plots use: ``gaca``, ``gaca+exchange+refine``, ``cbba-minsum``,
    ``milp``.

    CBBA's scoring changes the algorithm's behaviour, so it is part of the name; the
    exchange phase and refinement are steps after the auction and show as suffixes, in the
    order they run. A centralized solver's label is its name alone.
    """
    if algorithm in CENTRALIZED:
        return algorithm
    base = descriptor(algorithm).label(cbba_score) if algorithm in registry() else algorithm
    return base + (EXCHANGE_SUFFIX if exchange else "") + (REFINE_SUFFIX if refine else "")


def parse_label(label: str) -> LabelParts:
    """Inverse of :func:`algorithm_label`.

    ``cbba`` alone gives ``score=None`` so callers can apply their own default (which
    :func:`algorithm_label` turns into ``minsum``). Raises :class:`InputError` when the
    label names no known algorithm or is not in canonical order.
    """
    base, refine, exchange = label, False, False
    if base.endswith(REFINE_SUFFIX):
        base, refine = base[: -len(REFINE_SUFFIX)], True
    if base.endswith(EXCHANGE_SUFFIX):
        base, exchange = base[: -len(EXCHANGE_SUFFIX)], True
    algorithm, _, variant = base.partition("-")
    spec = registry().get(algorithm)
    if spec is not None and (not variant or variant in spec.variants):
        return LabelParts(algorithm, refine, variant or None, exchange)
    if label in CENTRALIZED:
        return LabelParts(label)
    known = [*registry(), *(spec.label(v) for spec in registry().values() for v in spec.variants),
             *CENTRALIZED]
    raise InputError(f"unknown algorithm label '{label}'; choose from {', '.join(known)} "
                     f"(decentralized ones take {EXCHANGE_SUFFIX} and then {REFINE_SUFFIX})")


def label_settings(label: str, settings: RunSettings) -> tuple[str, RunSettings]:
    """The algorithm of ``label`` and ``settings`` with what the label adds to them.

    A suffix turns its step on and a CBBA score replaces the settings' one; a step the
    settings turn on stays on (so ``label_settings(l, s)`` runs :func:`resolve_label`'s
    label). A centralized label runs without the decentralized steps.
    """
    parts = parse_label(label)
    if parts.algorithm in CENTRALIZED:
        return parts.algorithm, settings.with_(refine=False, exchange=False)
    variant = descriptor(parts.algorithm).variant
    chosen = {variant: parts.score} if variant and parts.score else {}
    return parts.algorithm, settings.with_(refine=parts.refine or settings.refine,
                                           exchange=parts.exchange or settings.exchange,
                                           **chosen)


def run_label(algorithm: str, settings: RunSettings) -> str:
    """The label records and plots give ``algorithm`` run under ``settings``."""
    return algorithm_label(algorithm, settings.refine, _variant(algorithm, settings),
                           settings.exchange)


def _variant(algorithm: str, settings: RunSettings) -> str | None:
    """The settings' value of the field ``algorithm``'s label names, if it has one."""
    spec = registry().get(algorithm)
    return getattr(settings, spec.variant) if spec is not None and spec.variant else None


def resolve_label(text: str, settings: RunSettings) -> str:
    """The canonical label of ``text`` once ``settings`` apply: ``--refine`` refines every
    decentralized label, ``--exchange`` adds the exchange phase to each, a bare ``cbba``
    takes ``--cbba-score``."""
    parts = parse_label(text)
    return algorithm_label(parts.algorithm, parts.refine or settings.refine,
                           parts.score or _variant(parts.algorithm, settings),
                           parts.exchange or settings.exchange)


# -- running ----------------------------------------------------------------------------------

def algorithm_options(algorithm: str, settings: RunSettings) -> dict[str, Any]:
    """Keyword options of ``make_allocator`` for ``algorithm`` under ``settings``: those its
    descriptor reads from the settings.

    ``exchange`` is passed only when set (``core.exchange`` wraps any registered allocator),
    so the options of a run without it are what they always were.
    """
    options = descriptor(algorithm).settings_options(settings)
    if settings.exchange:
        options["exchange"] = True
    return options


def solve(world: World, algorithm: str = "gaca",
          settings: RunSettings = RunSettings()) -> RunResult:
    """Allocate ``world`` with ``algorithm`` under ``settings``: the library's entry point.

    ``algorithm`` is a decentralized allocator (``gaca``, ``cbba``) or a centralized solver
    (``milp``, ``pyvrp``); every option is a field of ``settings``, and
    :func:`run_label` names the run. Centralized solvers get the whole world; decentralized
    allocators run in the in-process simulator with the settings' topology, loss, delay
    and round cap. Raises :class:`InputError` naming what is wrong with the request.
    """
    if algorithm in CENTRALIZED:
        if settings.refine or settings.exchange:
            raise InputError(f"algorithm: {algorithm} is a centralized solver; refine and "
                             "exchange are for decentralized allocators")
    elif algorithm not in registry():
        raise InputError(f"algorithm: unknown '{algorithm}'; choose from "
                         f"{', '.join((*registry(), *CENTRALIZED))} (options such as refine "
                         "or a CBBA score are RunSettings fields)")
    if algorithm in CENTRALIZED:
        return CENTRALIZED[algorithm](world, settings)
    result = simulate(world, algorithm, options=algorithm_options(algorithm, settings),
                      topology=settings.topology, loss=settings.loss, seed=settings.seed,
                      max_rounds=settings.max_rounds, refine=settings.refine,
                      delay=settings.delay)
    result.extra.update((name, getattr(settings, name))
                        for name in descriptor(algorithm).options.values())
    if settings.exchange:
        result.extra["exchange"] = True
    if settings.delay > 0.0:
        result.extra["delay"] = settings.delay
    return result


def solve_world(world: World, label: str, settings: RunSettings) -> RunResult:
    """Allocate ``world`` as a record ``label`` says (the command line's and the records'
    spelling), under ``settings`` as :func:`label_settings` completes them."""
    algorithm, settings = label_settings(label, settings)
    return solve(world, algorithm, settings)


def preflight(labels: Sequence[str], settings: RunSettings) -> None:
    """Run every label on a tiny world first, so a missing module, solver or a bad option is
    an :class:`InputError` before any output exists rather than a crash an hour into a run;
    an algorithm that raises anything else is broken (``RuntimeError``)."""
    world = make_world([[0.0, 0.0], [4.0, 0.0]], [[1.0, 1.0], [3.0, 1.0], [2.0, 3.0]],
                       name="preflight")
    for label in labels:
        try:
            solve_world(world, label, settings)
        except (ImportError, ValueError, OSError) as exc:  # missing piece or bad option
            raise InputError(f"{label} cannot run: {exc}") from None
        except Exception as exc:  # the algorithm itself is broken
            raise RuntimeError(f"{label} fails on a 2-robot world: {exc!r}") from exc
