"""A hostile process on the state topic, for the multi-process attack tests (not a test).

It reads a world message (``--world``, the text the coordinator publishes; it might as well
have read it off the world topic) and, from the first honest state of that world it hears
(the robots run it then) for ``--seconds``, publishes schema-valid states of that world
under robot ``--victim``'s id, built from the world message alone:

* ``final`` (issue 12, case 1): the victim's own round-1 state as a *final* state that
  announces the fleet's decision to stop converged after iteration 1, for rounds 1-3;
  unauthenticated, every other robot adopts it and stops on a one-round allocation.
* ``z999`` (case 3): the victim's round-1 state with every owner 999 for rounds 2-9, which
  wait in the other robots' inboxes for those rounds; unchecked, they raise IndexError.

``--sign-as IDENTITY`` seals the forgeries as that identity from ``--keystore``, as a robot
seals its states (a MAC per robot; signed with a version-1 keystore): an insider, holding
keys on the roster, but not the victim's. ``--ready FILE`` is written once the
forger's state publisher has matched ``--robots`` readers (a state published before that
reaches nobody) and the forgeries are built, so a test can wait for it before it publishes
the world.

    python test/ros_forger.py --attack final --world w.json --robots 5 --ready /tmp/ready
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import rclpy
from rclpy.executors import ExternalShutdownException
from std_msgs.msg import String

from gaca_ros.wire import codec
from gaca_ros.wire.codec import StateMessage
from gaca_ros.core.algorithms import make_allocator
from gaca_ros.core.topology import diameter, world_adjacency
from gaca_ros.ros.nodes import qos
from gaca_ros.ros.protocol import topics
from gaca_ros.wire.trust import Keystore, Trust, body_of

#: Seconds between two bursts of forgeries: a handful per world, as in the issue, not a
#: flood (a flood pushes honest states out of the readers' history, another attack).
PERIOD = 0.5


def forgeries(world_text: str, attack: str, victim: int) -> list[str]:
    """The forged state texts for one world message."""
    msg = codec.decode_world(world_text)
    world = msg.world
    adjacency = world_adjacency(world, msg.topology)
    agent = make_allocator(msg.algorithm, world, victim, adjacency=adjacency,
                           **dict(msg.options))
    agent.local_step()
    state = agent.outgoing_state()
    depth = diameter(adjacency)
    if attack == "final":
        messages = [StateMessage(msg.world_id, r, state, conv=(True,) * depth, final=True,
                                 stop=1, converged=True) for r in (1, 2, 3)]
    else:
        messages = [StateMessage(msg.world_id, r, state, conv=(False,) * depth)
                    for r in range(2, 10)]
    texts = [json.loads(codec.encode_state(m, n_agents=world.n_agents, n_tasks=world.n_tasks))
             for m in messages]
    if attack == "z999":
        texts = [{**t, "z": [999] * world.n_tasks} for t in texts]
    return [json.dumps(t, separators=(",", ":")) for t in texts]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--attack", choices=("final", "z999"), required=True)
    p.add_argument("--world", type=Path, required=True)
    p.add_argument("--victim", type=int, default=2)
    p.add_argument("--seconds", type=float, default=5.0)
    p.add_argument("--keystore", default="")
    p.add_argument("--sign-as", default="")
    p.add_argument("--robots", type=int, required=True)
    p.add_argument("--ready", type=Path, required=True)
    args = p.parse_args()
    trust = Trust(Keystore.load(args.keystore), args.sign_as) if args.sign_as else Trust()
    rclpy.init()
    node = rclpy.create_node("forger")
    pub = node.create_publisher(String, topics.STATE, qos.state(20))
    bursts: list[tuple[float, list[str]]] = []  # (until, texts)
    world_text = args.world.read_text(encoding="utf-8")
    texts = forgeries(world_text, args.attack, args.victim)
    robots = range(codec.decode_world(world_text).world.n_agents)
    # world id -> its forgeries (sealed as the robots seal states), until the robots start
    worlds = {json.loads(texts[0])["world_id"]: [trust.seal_to_robots(t, robots)
                                                 for t in texts]}

    def on_state(msg: String) -> None:
        body = json.loads(body_of(msg.data))
        texts = worlds.pop(body.get("world_id"), None)
        if texts is not None:
            bursts.append((time.monotonic() + args.seconds, texts))
            for text in texts:
                pub.publish(String(data=text))

    node.create_subscription(String, topics.STATE, on_state, qos.state(20))
    next_burst = time.monotonic()
    try:
        while rclpy.ok():
            rclpy.spin_once(node, timeout_sec=PERIOD)
            if not args.ready.exists() and pub.get_subscription_count() >= args.robots:
                args.ready.write_text("ready")
            now = time.monotonic()
            if now < next_burst:
                continue
            next_burst = now + PERIOD
            for until, texts in bursts:
                if now < until:
                    for text in texts:
                        pub.publish(String(data=text))
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
