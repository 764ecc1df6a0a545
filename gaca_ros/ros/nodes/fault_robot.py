"""The ``fault_robot`` node: a :class:`~gaca_ros.ros.nodes.robot.RobotNode` with fault injection.

Only test and experiment fleets start this executable (the fleet runner picks it when a
robot has a fault parameter set or the campaign simulates loss). It declares the robot's
parameters plus ``inject_loss``, ``inject_delay``, ``inject_delay_seconds``, ``inject_seed``
and ``kill_at_round``, runs its traffic through a
:class:`~gaca_ros.ros.protocol.faults.FaultInjector` and draws the simulated loss a world
message asks for. ``kill_at_round`` SIGKILLs the whole process, so it is refused in a
process that hosts several robots (``robot_ids``).
"""

from __future__ import annotations

import os
import signal

from gaca_ros.ros.protocol import params
from gaca_ros.ros.nodes import robot as robot_node
from gaca_ros.ros.protocol.faults import FaultInjector, FaultSettings
from gaca_ros.ros.nodes.robot import RobotNode


class FaultRobotNode(RobotNode):
    """A robot given a fault injector as its traffic hook (``RobotNode.traffic``)."""

    PARAMS = params.FAULT_ROBOT
    SIMULATES_LOSS = True

    def __init__(self, robot_id: int | None = None, **kwargs) -> None:
        super().__init__(robot_id, **kwargs)
        p = self.params
        if p.kill_at_round > 0 and len(p.robot_ids) > 1:
            self.destroy_node()
            raise ValueError("kill_at_round SIGKILLs the whole process: give the robot a "
                             "process of its own (one id in robot_ids)")
        self.faults = self.traffic = FaultInjector(
            FaultSettings(loss=p.inject_loss, delay=p.inject_delay,
                          delay_seconds=p.inject_delay_seconds, seed=p.inject_seed,
                          kill_at_round=p.kill_at_round),
            self.robot_id, kill=self._crash)

    def _crash(self) -> None:
        self.get_logger().warning(f"fault injection: SIGKILL instead of publishing round "
                                  f"{self.faults.settings.kill_at_round}")
        os.kill(os.getpid(), signal.SIGKILL)


def main(args: list[str] | None = None) -> None:
    robot_node.main(args, node_class=FaultRobotNode)


if __name__ == "__main__":
    main()
