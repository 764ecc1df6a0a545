"""The paper's homogeneous distance problem does not move: costs, iterations and routes of
every allocator on a sample of protocol worlds equal those recorded before heterogeneous
fleets landed (test/data/paper_baseline.json, computed at edb22fc), to the last bit."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from gaca_ros.core.generate import paper_worlds
from gaca_ros.service import RunSettings, solve_world

BASELINE = json.loads((Path(__file__).parent / "data" / "paper_baseline.json").read_text())
WORLDS = {w.name: w for w in paper_worlds(3, sizes=(5, 10))}


@pytest.mark.parametrize("run", BASELINE["runs"], ids=lambda r: f"{r['world']}-{r['label']}")
def test_paper_results_do_not_move(run):
    world = WORLDS[run["world"]]
    assert world.homogeneous
    result = solve_world(world, run["label"], RunSettings())
    assert (result.cost, result.iterations, result.routes) == \
        (run["cost"], run["iterations"], run["routes"])
