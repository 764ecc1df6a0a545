"""GACA options: one switch per place where the paper leaves a choice open.

The defaults are what measurement on the paper's protocol chose (see docs/gaca.md for the
passages each option interprets and the ablation table). The alternatives stay available
so the ablation can be re-run (``scripts/ablate_gaca.py``) and compared honestly.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from typing import Any, Literal, get_args

SplitCost = Literal["reconnect", "reconnect_any", "severed", "zero"]
BidStorage = Literal["edge", "action", "root"]
StealTest = Literal["cut", "root"]
PhiMode = Literal["true", "bids", "priced"]
WinnerRule = Literal["component", "greedy"]
Ranking = Literal["bid", "gain"]
Grouping = Literal["tasks", "agents"]


@dataclass(frozen=True)
class GacaConfig:
    """How the open points of the paper are read.

    c_split
        Split Claim surcharge. ``reconnect``: distance from the residual fragment's new end
        to the nearest endpoint of another unassigned group, minus the severed edge;
        ``reconnect_any``: the same, but robots' route tails count as places to reconnect.
        ``severed``: the severed edge's weight. ``zero``: no surcharge.
    bid_storage
        What ``y`` records on the tasks an action acquires. ``edge``: each task's incoming
        travel edge (the root gets the connection distance); ``action``: the action's bid
        on every acquired task; ``root``: the bid on the root task only (literal reading).
    steal_test
        Which entry a steal's bid must beat. ``cut``: the victim's ``y`` at the first task
        that changes hands (so ``edge`` storage makes every steal a strict saving);
        ``root``: the victim's ``y`` at the stealer's root (literal ``b < y_{i,r}``).
    phi
        Winner score. ``true``: total travel of the sender's allocation (unassigned groups
        count their internal length); ``bids``: the paper's sum of internal cost plus the
        stored bid of each group's entry task; ``priced``: ``true``, except that a claim
        is charged its bid (so a Split Claim pays for the residual it leaves behind).
    winners
        ``component``: one winner per conflict-graph component (paper). ``greedy``: after a
        winner is chosen its conflicting senders drop out and the rest of the component is
        resolved again, so independent actions in one component can all succeed.
    ranking
        How an agent picks among its own valid actions. ``bid``: lowest bid (paper).
        ``gain``: steals ranked by their saving before any claim, then claims by bid.
    reverse_split_steal
        Also allow a Split Steal that enters the victim's suffix at its far end.
    split_from_endpoint
        Also allow a Split Claim that enters a group at an endpoint and stops inside it.
    grouping
        ``tasks``: the paper's preprocessing, task positions only. ``agents``: its edges
        are also cut where a robot start lies between their ends (the paper's future work,
        ``core.gaca.grouping.cut_at_starts``).
    """

    c_split: SplitCost = "reconnect"
    bid_storage: BidStorage = "edge"
    steal_test: StealTest = "cut"
    phi: PhiMode = "priced"
    winners: WinnerRule = "greedy"
    ranking: Ranking = "bid"
    reverse_split_steal: bool = True
    split_from_endpoint: bool = True
    grouping: Grouping = "tasks"

    def __post_init__(self) -> None:
        allowed = {
            "c_split": get_args(SplitCost), "bid_storage": get_args(BidStorage),
            "steal_test": get_args(StealTest), "phi": get_args(PhiMode),
            "winners": get_args(WinnerRule), "ranking": get_args(Ranking),
            "grouping": get_args(Grouping),
        }
        for name, choices in allowed.items():
            if getattr(self, name) not in choices:
                raise ValueError(f"GACA option {name}={getattr(self, name)!r}; "
                                 f"choose from {', '.join(choices)}")
        for name in ("reverse_split_steal", "split_from_endpoint"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"GACA option {name} must be a bool")

    @classmethod
    def from_options(cls, options: dict[str, Any]) -> "GacaConfig":
        """Build from keyword options, rejecting unknown names with a clear error."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(options) - known)
        if unknown:
            raise ValueError(f"unknown GACA option(s): {', '.join(unknown)}; "
                             f"known: {', '.join(sorted(known))}")
        return cls(**options)

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)
