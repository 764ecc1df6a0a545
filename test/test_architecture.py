"""The layers of docs/architecture.md hold: no import cycles, nothing imports the command
line, rclpy only in the nodes, and every command that does not start ROS runs without it.

Imports are read from the source (``ast``), at module level, inside functions and under
``TYPE_CHECKING`` alike, so a lazy import cannot hide a cycle.
"""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "gaca_ros"
#: Imported by the subprocess before the command line: importing rclpy (or a ROS message
#: package) fails there as on a machine without ROS.
BLOCK_ROS = """
import sys
BLOCKED = {"rclpy", "rcl_interfaces", "std_msgs", "geometry_msgs", "nav_msgs",
           "diagnostic_msgs", "visualization_msgs", "launch", "launch_ros"}
class Blocker:
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in BLOCKED:
            raise ModuleNotFoundError(f"No module named {name!r} (blocked)", name=name)
        return None
sys.meta_path.insert(0, Blocker())
from gaca_ros.cli import main
sys.exit(main(sys.argv[1:]))
"""


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {module_name(p): p for p in PACKAGE.rglob("*.py")}


def imports_of(path: Path) -> set[str]:
    """Every module ``path`` imports, resolved to a module of the package where it is one
    (``from gaca_ros.wire import codec`` is ``gaca_ros.wire.codec``), else as written."""
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            assert node.level == 0, f"{path}: relative import"
            base = node.module or ""
            out.update(f"{base}.{a.name}" if f"{base}.{a.name}" in MODULES else base
                       for a in node.names)
    return out


GRAPH = {name: {m for m in imports_of(path) if m in MODULES and m != name}
         for name, path in MODULES.items()}


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_the_cycle_finder_finds_a_cycle_through_a_lazy_import() -> None:
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert cycles(graph) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_the_import_walk_sees_imports_inside_functions() -> None:
    # the robot node imports the fleet robot only inside main(): it must still be an edge
    assert "gaca_ros.ros.nodes.fleet_robot" in GRAPH["gaca_ros.ros.nodes.robot"]
    assert "gaca_ros.oracle" in GRAPH["gaca_ros.service"]


def test_no_import_cycles() -> None:
    assert cycles(GRAPH) == []


def test_every_import_of_the_package_names_a_module_that_exists() -> None:
    """Code written against the old layout (``gaca_ros.solve``, ``gaca_ros.ros.robot_node``,
    see docs/architecture.md) fails here by name, not at run time in a node process."""
    missing = sorted(f"{name} imports {dep}" for name, path in MODULES.items()
                     for dep in imports_of(path)
                     if dep.split(".")[0] == "gaca_ros" and dep not in MODULES)
    assert missing == []


def in_cli(module: str) -> bool:
    """``gaca_ros.cli`` or a module of it (not ``gaca_ros.client``, which merely starts so)."""
    return module == "gaca_ros.cli" or module.startswith("gaca_ros.cli.")


def test_only_the_command_line_imports_the_command_line() -> None:
    offenders = sorted(f"{name} imports {dep}" for name, deps in GRAPH.items()
                       if not in_cli(name) for dep in deps if in_cli(dep))
    assert offenders == []
    assert not in_cli("gaca_ros.client.view") and in_cli("gaca_ros.cli.fleet")


def test_the_core_imports_only_the_core() -> None:
    offenders = sorted(f"{name} imports {dep}" for name, deps in GRAPH.items()
                       if name.startswith("gaca_ros.core") for dep in deps
                       if not dep.startswith("gaca_ros.core"))
    assert offenders == []


def test_rclpy_is_imported_at_module_level_only_by_nodes_and_their_runtime() -> None:
    allowed = ("gaca_ros.ros.nodes", "gaca_ros.ros.runtime")
    offenders = []
    for name, path in MODULES.items():
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in tree.body:  # module level only: functions may import it when called
            names = ([a.name for a in node.names] if isinstance(node, ast.Import) else
                     [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            if any(n.split(".")[0] == "rclpy" for n in names) and not name.startswith(allowed):
                offenders.append(name)
    assert offenders == []


def gaca(tmp_path: Path, *args: str | Path) -> subprocess.CompletedProcess[str]:
    """``gaca ARGS`` in a subprocess where importing rclpy fails."""
    return subprocess.run([sys.executable, "-c", BLOCK_ROS, *map(str, args)], cwd=tmp_path,
                          capture_output=True, text=True, timeout=300, check=False)


def test_the_blocker_blocks_rclpy(tmp_path: Path) -> None:
    done = subprocess.run([sys.executable, "-c", BLOCK_ROS.replace(
        "from gaca_ros.cli import main", "import rclpy")], capture_output=True, text=True,
        check=False)
    assert done.returncode == 1 and "rclpy" in done.stderr and "blocked" in done.stderr


@pytest.mark.slow
def test_non_ros_commands_run_without_rclpy(tmp_path: Path) -> None:
    ran = []

    def ok(*args: str | Path) -> subprocess.CompletedProcess[str]:
        done = gaca(tmp_path, *args)
        assert done.returncode == 0, (args, done.stdout, done.stderr)
        ran.append(args[0])
        return done

    ok("worlds", "--protocol", "custom", "--agents", "2", "--tasks", "4", "-n", "2",
       "-o", "w.json")
    line = json.loads(ok("solve", "w.json", "--exchange", "--refine").stdout.splitlines()[0])
    assert line["converged"] and line["cost"] > 0
    ok("experiment", "--transport", "inproc", "--worlds", "w.json", "--algorithms", "gaca",
       "--jobs", "1", "--out", "r.jsonl")
    ok("plot", "r.jsonl", "--out-dir", "figures")
    assert any((tmp_path / "figures").glob("*.png"))
    ok("scenarios", "--robots", "2", "-n", "1", "--seed", "1", "-o", "scen")
    scenario = next((tmp_path / "scen").glob("*.json"))
    ok("online", scenario, "--no-milp", "--out", "run")
    assert (tmp_path / "run" / "summary.json").is_file()
    ok("keystore", "create", "keys", "--robots", "2")
    assert ran == ["worlds", "solve", "experiment", "plot", "scenarios", "online", "keystore"]


def test_ros_commands_say_they_need_rclpy(tmp_path: Path) -> None:
    (tmp_path / "w.json").write_text(json.dumps(
        {"name": "w", "agents": [[0, 0], [4, 0]], "tasks": [[1, 1], [3, 1]]}))
    (tmp_path / "s.json").write_text(json.dumps(
        {"name": "s", "agents": [[0, 0], [4, 0]], "tasks": [[1, 1], [3, 1]]}))
    for args in (("demo", "--out-dir", "demo"),
                 ("experiment", "--transport", "ros", "--worlds", "w.json", "--out", "r.jsonl"),
                 ("fleet", "s.json", "--out", "run")):
        done = gaca(tmp_path, *args)
        assert done.returncode == 2, (args, done.stderr)
        assert "needs ROS 2 Jazzy rclpy" in done.stderr and "Traceback" not in done.stderr
    assert not any(p.name in {"demo", "r.jsonl", "run"} for p in tmp_path.iterdir())


def test_every_algorithm_is_a_package_with_a_descriptor_and_a_payload_schema() -> None:
    """Adding an algorithm is one package of ``core`` (with its ``algorithm`` module) and
    one payload schema: the registry, the codec and the receivers' checks find both."""
    from gaca_ros.core.algorithms import ALGORITHMS, registry
    from gaca_ros.wire.codec import default_codec

    found = {p.parent.name for p in (PACKAGE / "core").glob("*/algorithm.py")}
    assert set(registry()) == found == set(ALGORITHMS) >= {"gaca", "cbba"}
    assert ALGORITHMS[0] == "gaca"  # the paper's algorithm is listed first
    schemas = ROOT / "msg_schemas"
    for spec in registry().values():
        assert (schemas / spec.payload_schema).is_file(), spec.name
        assert spec.state_check is not None
    assert set(default_codec().payload_algorithms) == set(registry())


def test_module_docstrings_say_what_and_why_in_at_most_15_lines() -> None:
    long = {name: len(doc.splitlines()) for name, path in MODULES.items()
            if (doc := ast.get_docstring(ast.parse(path.read_text(encoding="utf-8")),
                                         clean=False)) and len(doc.splitlines()) > 15}
    assert long == {}  # the rest goes to docs/ (docs/modules.md) or commit bodies
