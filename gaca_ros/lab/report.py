"""Summaries of experiment records: the terminal table, the paper comparison and report.md.

Everything here is a pure function of records, so ``gaca experiment`` (end-of-run table),
``gaca plot`` (report and figures) and the tests share one definition of every number.
Percent optimality only ever comes from records whose optimum is proven; the rest are
counted as excluded, never silently averaged in.
"""

from __future__ import annotations

import math
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable, Mapping, Sequence, TypeVar

import numpy as np

from gaca_ros.core.metrics import quartiles
from gaca_ros.lab.records import Record
from gaca_ros.service import ORACLE_LABEL

#: Datasets told apart by world-name prefix (``core.generate`` names its worlds this way).
DATASETS = ("paper", "variety")
#: Records of worlds from a file or any other source.
OTHER_DATASET = "worlds"

#: The paper's claims (Section 5): GACA median ~97% with IQR ~95-99 at every swarm size;
#: CBBA median 81-84% with IQR 77-90; GACA at most 14 iterations and >= 90% mean
#: optimality in every variety cell; GACA 13-16 points ahead of CBBA.
PAPER_GACA_MEDIAN = 97.0
PAPER_GACA_IQR = (95.0, 99.0)
PAPER_CBBA_MEDIAN = (81.0, 84.0)
PAPER_CBBA_IQR = (77.0, 90.0)
PAPER_MAX_ITERATIONS = 14
PAPER_CELL_OPTIMALITY = 90.0
PAPER_ADVANTAGE = (13.0, 16.0)
#: "Approximately" in the paper is read as within this many percentage points.
TOLERANCE = 1.0

#: What a per-size claim measures: one size's records, or a pair of labels' records.
T = TypeVar("T")


def dataset_of(world: str) -> str:
    """``paper``, ``variety`` or ``worlds``, from the generator's world-name prefix."""
    prefix = world.split("-", 1)[0]
    return prefix if prefix in DATASETS else OTHER_DATASET


def label_rank(label: str) -> tuple[int, str]:
    """Sort key putting GACA first, then CBBA, other algorithms, the oracle last."""
    family = label.split("-", 1)[0].split("+", 1)[0]
    order = {"gaca": 0, "cbba": 1, ORACLE_LABEL: 3}
    return (order.get(family, 2), label)


def is_gaca(label: str) -> bool:
    return label.split("+", 1)[0] == "gaca"


def is_cbba(label: str) -> bool:
    return label.startswith("cbba")


def labels_of(records: Iterable[Record], *, oracle: bool = True) -> list[str]:
    """The algorithm labels present, in :func:`label_rank` order."""
    labels = {r.algorithm for r in records if oracle or r.algorithm != ORACLE_LABEL}
    return sorted(labels, key=label_rank)


def swarm_size_records(records: Sequence[Record]) -> list[Record]:
    """The records Figs. 2-3 and the per-size comparison use.

    The paper protocol's worlds when there are any (the variety grid has another task
    distribution and would blur the comparison), else every non-variety record, else all.
    """
    for keep in (lambda r: dataset_of(r.world) == "paper",
                 lambda r: dataset_of(r.world) != "variety"):
        chosen = [r for r in records if keep(r)]
        if chosen:
            return chosen
    return list(records)


def optimality_values(records: Iterable[Record]) -> list[float]:
    """Percent optimality of the records that have one (proven optimum, valid allocation)."""
    return [r.percent_optimality for r in records if r.percent_optimality is not None]


def iteration_values(records: Iterable[Record]) -> list[int]:
    """Iterations of converged runs: a capped run's count measures the cap, not the method."""
    return [r.iterations for r in records if r.converged and r.iterations is not None]


@dataclass(frozen=True)
class SummaryRow:
    """One line of the summary: an algorithm on the worlds of one dataset and swarm size.

    ``excluded`` counts records whose optimum is not proven; ``q1``/``median``/``q3`` are
    NaN when no record has a percent optimality, and iterations ``None`` when none
    converged or the method has no iterations (the oracle).
    """

    dataset: str
    algorithm: str
    agents: int
    n: int
    excluded: int
    q1: float
    median: float
    q3: float
    iterations_median: float | None
    iterations_max: int | None
    non_converged: int
    seconds_median: float


def summary_row(dataset: str, algorithm: str, agents: int,
                records: Sequence[Record]) -> SummaryRow:
    """The summary of one group of records (all of one algorithm, dataset and size)."""
    q1, median, q3 = quartiles(optimality_values(records))
    iters = iteration_values(records)
    return SummaryRow(
        dataset=dataset, algorithm=algorithm, agents=agents, n=len(records),
        excluded=sum(not r.proven for r in records), q1=q1, median=median, q3=q3,
        iterations_median=float(np.median(iters)) if iters else None,
        iterations_max=max(iters) if iters else None,
        non_converged=sum(not r.converged for r in records),
        seconds_median=float(np.median([r.seconds for r in records])))


def group_by(records: Iterable[Record],
             key: Callable[[Record], tuple]) -> dict[tuple, list[Record]]:
    groups: dict[tuple, list[Record]] = defaultdict(list)
    for record in records:
        groups[key(record)].append(record)
    return dict(groups)


def summarize(records: Iterable[Record]) -> list[SummaryRow]:
    """Per (dataset, algorithm, swarm size) summary rows, in display order."""
    groups = group_by(records, lambda r: (dataset_of(r.world), r.algorithm, r.agents))
    datasets = (*DATASETS, OTHER_DATASET)

    def order(key: tuple) -> tuple:
        return (datasets.index(key[0]), label_rank(key[1]), key[2])

    return [summary_row(dataset, algorithm, agents, groups[(dataset, algorithm, agents)])
            for dataset, algorithm, agents in sorted(groups, key=order)]


def _num(value: float | None, digits: int = 1) -> str:
    if value is None or not math.isfinite(value):
        return "-"
    return f"{value:.{digits}f}"


def _iqr(row: SummaryRow) -> str:
    return "-" if not math.isfinite(row.q1) else f"{row.q1:.1f}-{row.q3:.1f}"


def render_table(header: Sequence[str], rows: Sequence[Sequence[str]], *,
                 markdown: bool = False) -> str:
    """A fixed-width text table (numbers right-aligned) or a GitHub markdown table."""
    if markdown:
        lines = [header, ["---"] * len(header), *rows]
        return "\n".join("| " + " | ".join(line) + " |" for line in lines) + "\n"
    widths = [max(len(str(c)) for c in col) for col in zip(header, *rows)]
    left = [not any(ch.isdigit() for ch in "".join(col[1:])) for col in zip(header, *rows)]

    def fmt(line: Sequence[str]) -> str:
        cells = [c.ljust(w) if lj else c.rjust(w) for c, w, lj in zip(line, widths, left)]
        return "  ".join(cells).rstrip()

    return "\n".join(fmt(line) for line in [header, *rows]) + "\n"


SUMMARY_HEADER = ("set", "algorithm", "agents", "n", "excl", "median %", "IQR %",
                  "iters med", "iters max", "non-conv", "sec med")


def format_summary(rows: Sequence[SummaryRow], *, markdown: bool = False) -> str:
    """The summary table, plus a note on how many records were excluded and why."""
    cells = [[r.dataset, r.algorithm, str(r.agents), str(r.n), str(r.excluded),
              _num(r.median, 2), _iqr(r), _num(r.iterations_median),
              "-" if r.iterations_max is None else str(r.iterations_max),
              str(r.non_converged), _num(r.seconds_median, 3)] for r in rows]
    table = render_table(SUMMARY_HEADER, cells, markdown=markdown)
    excluded = sum(r.excluded for r in rows)
    note = (f"{excluded} record(s) excluded from percent optimality: the MILP stopped "
            "before proving its optimum (time limit or gap).\n" if excluded else
            "Every optimum is proven; no record excluded from percent optimality.\n")
    return table + ("\n" if markdown else "") + note


def variety_cells(records: Iterable[Record],
                  label: str) -> dict[tuple[int, int], tuple[float, float]]:
    """(agents, tasks) -> (mean percent optimality, mean iterations) of one algorithm on the
    variety grid (Figs. 4-5); NaN where a cell has no usable value."""
    chosen = [r for r in records if r.algorithm == label and dataset_of(r.world) == "variety"]
    cells = group_by(chosen, lambda r: (r.agents, r.tasks))

    def mean(values: Sequence[float]) -> float:
        return float(np.mean(values)) if values else float("nan")

    return {key: (mean(optimality_values(rs)), mean(iteration_values(rs)))
            for key, rs in sorted(cells.items())}


@dataclass(frozen=True)
class Target:
    """One of the paper's claims, what this run measured, and whether it holds.

    ``met`` is ``None`` when the results hold no data to judge the claim.
    """

    claim: str
    paper: str
    ours: str
    met: bool | None


def _by_size(records: Sequence[Record], label: str) -> dict[int, list[Record]]:
    groups = group_by((r for r in records if r.algorithm == label), lambda r: (r.agents,))
    return {key[0]: groups[key] for key in sorted(groups)}


def _median(values: Sequence[float]) -> float:
    return quartiles(values)[1]


def _per_size_target(claim: str, paper: str, sizes: Mapping[int, T],
                     measure: Callable[[T], float],
                     holds: Callable[[float], bool]) -> Target:
    """A claim that must hold at every swarm size; ``ours`` lists the value per size."""
    values = {n: measure(rs) for n, rs in sizes.items()}
    values = {n: v for n, v in values.items() if math.isfinite(v)}
    if not values:
        return Target(claim, paper, "no data", None)
    ours = ", ".join(f"{n}: {v:.1f}" for n, v in values.items())
    return Target(claim, paper, ours, all(holds(v) for v in values.values()))


def _worst_target(claim: str, paper: str, values: Iterable[float],
                  worst: Callable[[list[float]], float], holds: Callable[[float], bool],
                  over: str) -> Target:
    """A claim about the worst of ``values`` (``worst`` is ``min`` or ``max``)."""
    finite = [v for v in values if math.isfinite(v)]
    if not finite:
        return Target(claim, paper, "no data", None)
    value = worst(finite)
    return Target(claim, paper, f"{worst.__name__} {value:.1f} over {len(finite)} {over}",
                  holds(value))


def gaca_targets(records: Sequence[Record], label: str) -> list[Target]:
    """The paper's claims about GACA, judged for one GACA label.

    "All configurations converge within 14 iterations" is judged per run on the swarm-size
    worlds (Fig. 3), per run over every world (strict), and per variety cell mean (what the
    heatmap shows), since the paper leaves it open.
    """
    sized_records = [r for r in swarm_size_records(records) if r.algorithm == label]
    sized = _by_size(sized_records, label)
    ours = [r for r in records if r.algorithm == label]
    cells = list(variety_cells(records, label).values())
    low, high = PAPER_GACA_IQR
    most, least = PAPER_MAX_ITERATIONS, PAPER_CELL_OPTIMALITY
    failed = sum(not r.converged for r in ours)
    return [
        _per_size_target(f"{label}: median optimality ~{PAPER_GACA_MEDIAN:.0f}% at every "
                         "size", f"~{PAPER_GACA_MEDIAN:.0f}%", sized,
                         lambda rs: _median(optimality_values(rs)),
                         lambda v: v >= PAPER_GACA_MEDIAN - TOLERANCE),
        _per_size_target(f"{label}: IQR lower quartile ~{low:.0f}% or better at every size",
                         f"IQR {low:.0f}-{high:.0f}%", sized,
                         lambda rs: quartiles(optimality_values(rs))[0],
                         lambda v: v >= low - TOLERANCE),
        _worst_target(f"{label}: every swarm-size run (Fig. 3) converges within {most} "
                      "iterations", f"<= {most}", iteration_values(sized_records), max,
                      lambda v: v <= most, "runs"),
        _worst_target(f"{label}: every run of every set converges within {most} iterations",
                      f"<= {most}", iteration_values(ours), max, lambda v: v <= most, "runs"),
        _worst_target(f"{label}: every variety cell's mean iterations <= {most}",
                      f"<= {most}", [c[1] for c in cells], max, lambda v: v <= most,
                      "cells"),
        _worst_target(f"{label}: every variety cell >= {least:.0f}% mean optimality",
                      f">= {least:.0f}% in 656 cells", [c[0] for c in cells], min,
                      lambda v: v >= least, "cells"),
        Target(f"{label}: every run converges", "all",
               f"{failed} of {len(ours)} did not" if ours else "no data",
               failed == 0 if ours else None),
    ]


def cbba_targets(records: Sequence[Record], label: str) -> list[Target]:
    """Whether one CBBA variant reproduces the paper's baseline numbers (median 81-84%)."""
    sized = _by_size(swarm_size_records(records), label)
    low, high = PAPER_CBBA_MEDIAN
    return [_per_size_target(f"{label}: median optimality {low:.0f}-{high:.0f}% (baseline)",
                             f"{low:.0f}-{high:.0f}%", sized,
                             lambda rs: _median(optimality_values(rs)),
                             lambda v: low - TOLERANCE <= v <= high + TOLERANCE)]


def comparison_targets(records: Sequence[Record], gaca: str, cbba: str) -> list[Target]:
    """The paper's GACA-vs-CBBA claims: 13-16 points ahead, no more iterations."""
    sized = swarm_size_records(records)
    ahead, behind = _by_size(sized, gaca), _by_size(sized, cbba)
    both = {n: (ahead[n], behind[n]) for n in ahead if n in behind}
    low, high = PAPER_ADVANTAGE

    def advantage(pair: tuple[list[Record], list[Record]]) -> float:
        return _median(optimality_values(pair[0])) - _median(optimality_values(pair[1]))

    def fewer(pair: tuple[list[Record], list[Record]]) -> float:
        return _median(iteration_values(pair[1])) - _median(iteration_values(pair[0]))

    return [
        _per_size_target(f"{gaca} vs {cbba}: median optimality ahead by {low:.0f}-{high:.0f} "
                         "points", f"+{low:.0f} to +{high:.0f}", both, advantage,
                         lambda v: v >= low - TOLERANCE),
        _per_size_target(f"{gaca} vs {cbba}: median iterations no higher (CBBA minus GACA)",
                         "~1 fewer", both, fewer, lambda v: v >= 0),
    ]


def paper_targets(records: Sequence[Record]) -> list[Target]:
    """Every claim of Section 5 that the records can speak to, for every label present."""
    labels = labels_of(records, oracle=False)
    gacas, cbbas = [x for x in labels if is_gaca(x)], [x for x in labels if is_cbba(x)]
    targets = [t for g in gacas for t in gaca_targets(records, g)]
    targets += [t for c in cbbas for t in cbba_targets(records, c)]
    targets += [t for g in gacas for c in cbbas for t in comparison_targets(records, g, c)]
    return targets


def _verdict(met: bool | None) -> str:
    return {True: "met", False: "**not met**", None: "no data"}[met]


def comparison_table(records: Sequence[Record]) -> str:
    """Markdown: per swarm size, each algorithm's median [IQR] and iterations, with the
    paper's figures in the first row."""
    sized = swarm_size_records(records)
    labels = labels_of(sized, oracle=False)
    header = ["agents", *(f"{x} % opt median [IQR]" for x in labels),
              *(f"{x} iters median / max" for x in labels)]

    def paper_cell(label: str) -> tuple[str, str]:
        if is_gaca(label):
            low, high = PAPER_GACA_IQR
            return f"~{PAPER_GACA_MEDIAN:.0f} [{low:.0f}-{high:.0f}]", \
                f"max <= {PAPER_MAX_ITERATIONS}"
        if is_cbba(label):
            (m_lo, m_hi), (i_lo, i_hi) = PAPER_CBBA_MEDIAN, PAPER_CBBA_IQR
            return f"{m_lo:.0f}-{m_hi:.0f} [{i_lo:.0f}-{i_hi:.0f}]", "~1 more than GACA"
        return "-", "-"

    papers = [paper_cell(x) for x in labels]
    rows = [["paper", *(p[0] for p in papers), *(p[1] for p in papers)]]
    for n in sorted({r.agents for r in sized}):
        groups = [[r for r in sized if r.agents == n and r.algorithm == x] for x in labels]
        opt = [quartiles(optimality_values(g)) for g in groups]
        its = [iteration_values(g) for g in groups]
        rows.append([str(n), *(f"{m:.1f} [{a:.1f}-{b:.1f}]" if math.isfinite(m) else "-"
                               for a, m, b in opt),
                     *(f"{np.median(i):.1f} / {max(i)}" if i else "-" for i in its)])
    return render_table(header, rows, markdown=True)


def _size_source(records: Sequence[Record]) -> str:
    sets = sorted({dataset_of(r.world) for r in records})
    note = "" if sets == ["paper"] else " (no paper-protocol worlds in the results)"
    return (f"Worlds of set(s) {', '.join(sets)}: {len({r.world for r in records})} "
            f"worlds{note}.")


def report_markdown(records: Sequence[Record], figures: Sequence[str | Path],
                    source: str | Path | None = None) -> str:
    """The short reproduction report: paper comparison, verdicts, summary, figure list."""
    worlds = {r.world for r in records}
    excluded = sum(not r.proven for r in records if r.algorithm == ORACLE_LABEL)
    lines = ["# GACA reproduction report", ""]
    if source is not None:
        lines.append(f"Results: `{source}`.")
    lines += [
        f"{len(records)} records over {len(worlds)} worlds; algorithms: "
        f"{', '.join(labels_of(records))}. Percent optimality is 100 x MILP optimum / "
        "algorithm cost, counted only where the MILP optimum is proven "
        f"({excluded} world(s) without a proven optimum excluded).", "",
        "## Per swarm size against the paper (Figs. 2-3)", "",
        _size_source(swarm_size_records(records)), "",
        comparison_table(records),
        "## The paper's claims", "",
        render_table(("claim", "paper", "ours", "verdict"),
                     [[t.claim, t.paper, t.ours, _verdict(t.met)]
                      for t in paper_targets(records)], markdown=True),
        "The paper does not say which score its CBBA used, so every CBBA variant present is "
        "judged on its own; a variant well above 81-84% is a stronger baseline than the "
        "paper's, and the GACA-vs-CBBA claims are not expected to hold against it. "
        f'"~{PAPER_GACA_MEDIAN:.0f}%" is read as within {TOLERANCE:.0f} point(s).', "",
        "## Summary", "",
        format_summary(summarize(records), markdown=True),
        "## Figures", "",
        *(f"- `{Path(f).name}`" for f in figures), "",
    ]
    return "\n".join(lines)


def write_report(records: Sequence[Record], figures: Sequence[str | Path], path: str | Path,
                 source: str | Path | None = None) -> Path:
    """Write :func:`report_markdown` to ``path`` and return it."""
    path = Path(path)
    path.write_text(report_markdown(records, figures, source), encoding="utf-8")
    return path
