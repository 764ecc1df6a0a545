"""The ``gaca`` command line: one module per subcommand, each exposing ``register(sub)``.

Exit codes: 0 success, 1 a run failed (e.g. did not converge), 2 bad input or usage.
Bad input is what validation refuses (:class:`UsageError`, ``solve.InputError`` and the
``core.world.WorldError`` of a bad world file); any other exception is a bug and surfaces
with its traceback (exit 1), whatever was printed before it.
"""

from __future__ import annotations

import argparse
import sys
from importlib import import_module
from typing import Sequence

from gaca_ros.core.world import WorldError
from gaca_ros.service import InputError

#: Subcommand modules under gaca_ros.cli, in help order.
SUBCOMMANDS = ("demo", "solve", "worlds", "maps", "experiment", "plot", "scenarios",
               "online", "fleet", "keystore", "operate", "dashboard")


class UsageError(Exception):
    """Bad input detected after argument parsing; printed as one line, exit code 2."""


def require_ros(what: str, instead: str = "") -> None:
    """Refuse ``what`` (a command that starts ROS node processes) in one line where rclpy
    cannot be imported, rather than a traceback from every node it would start. The other
    commands never import rclpy, so they run on machines without ROS (a Dask worker)."""
    try:
        import rclpy  # noqa: F401
    except ImportError as exc:
        raise UsageError(f"{what} needs ROS 2 Jazzy rclpy, which cannot be imported here "
                         f"({exc}; ./scripts/setup.sh installs it){instead}") from None


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="gaca", description="Decentralised multi-robot task allocation (GACA, CBBA, MILP).")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in SUBCOMMANDS:
        try:
            module = import_module(f"gaca_ros.cli.{name}")
        except ModuleNotFoundError as exc:
            if exc.name != f"gaca_ros.cli.{name}":
                raise
            continue
        module.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.run(args) or 0)
    except (UsageError, InputError, WorldError) as exc:  # refused input, nothing written
        print(f"gaca {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"gaca {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0


if __name__ == "__main__":
    sys.exit(main())
