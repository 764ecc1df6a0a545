"""``gaca keystore``: create a signing keystore for a fleet (see ``gaca_ros.wire.trust``)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from gaca_ros.cli import UsageError
from gaca_ros.wire.trust import KEYSTORE_ENV, Keystore, create_keystore


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("keystore", help="create or list a message-signing keystore",
                       description="Ed25519 keys for signed messages (one per robot, the "
                       "coordinator, the oracle and each task source) and an X25519 key per "
                       "robot for the MACs on states. Nodes use it through their 'keystore' "
                       f"parameter or ${KEYSTORE_ENV}.")
    action = p.add_subparsers(dest="action", required=True, metavar="ACTION")
    create = action.add_parser("create", help="write a new keystore (never overwrites)")
    create.add_argument("directory", type=Path, help="new or empty directory")
    create.add_argument("--robots", type=int, required=True, help="robots 0..N-1 get a key")
    create.add_argument("--task-sources", type=int, default=1,
                        help="task sources 0..K-1 get a key (default: 1)")
    create.set_defaults(run=run_create)
    show = action.add_parser("list", help="print the identities on a keystore's roster")
    show.add_argument("directory", type=Path)
    show.set_defaults(run=run_list)


def run_create(args: argparse.Namespace) -> int:
    try:  # a directory in use or a bad count: the user's input, nothing written
        root = create_keystore(args.directory, robots=args.robots,
                               task_sources=args.task_sources)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    keystore = Keystore.load(root)
    print(f"wrote {len(keystore.keys)} signing and {len(keystore.exchange)} exchange key pairs "
          f"and the roster to {root}; keep {root}/private secret and give each node only its "
          "own keys", file=sys.stderr)
    return 0


def run_list(args: argparse.Namespace) -> int:
    try:
        keystore = Keystore.load(args.directory)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    for identity in sorted(keystore.keys):  # robots with an exchange key take MACs
        print(identity + (" +exchange" if identity in keystore.exchange else ""))
    return 0
