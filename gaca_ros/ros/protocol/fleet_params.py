"""Fleet-mode parameters, one table per node, defaults read from ``config/fleet_*.yaml``.

Plain data (no rclpy), built like the other nodes' tables in :mod:`gaca_ros.ros.protocol.params`:
the YAML holds the defaults, this module the descriptions and ranges. Times are seconds of
ROS time, which is simulated time when ``use_sim_time`` is on: ``gaca fleet`` scales the
timeouts by its time scale so that they mean the same wall-clock margins at any speed.
"""

from __future__ import annotations

from typing import Any, Sequence

from gaca_ros.core.online.scenario import Profile
from gaca_ros.core.world import WorldError, agent_fields
# the same table builder as every other node's parameters (YAML defaults + descriptions)
from gaca_ros.ros.protocol.params import _LIMITS, FLOAT_MAX, INT_MAX, Param
from gaca_ros.ros.protocol.params import _Doc as Doc
from gaca_ros.ros.protocol.params import _table as table

#: The pose message types a robot accepts, by parameter value.
POSE_TYPES = ("pose_stamped", "odometry", "pose_with_covariance")
_SECONDS = (1e-3, FLOAT_MAX)

FLEET_ROBOT: tuple[Param, ...] = table("fleet_robot", {
    "robot_id": Doc("This robot's id (unique in the fleet).", (0, INT_MAX)),
    "robot_ids": Doc("Run one robot per id in this process, each in its namespace "
                     "/robot_<id>, instead of robot_id alone.", array_of=int),
    "algorithm": Doc("Allocator of each epoch: gaca or cbba."),
    "exchange": Doc("A decentralized exchange phase after each epoch's auction (every robot "
                    "of the fleet must set the same)."),
    "pose_topic": Doc("Where the pose comes from (relative: in the robot's namespace); e.g. "
                      "amcl_pose with pose_type pose_with_covariance."),
    "pose_type": Doc("Type of pose_topic: pose_stamped, odometry (nav_msgs/Odometry) or "
                     "pose_with_covariance (what AMCL publishes)."),
    "goal_tolerance": Doc("A task is done when the pose is this close to it (m).",
                          (0.0, FLOAT_MAX)),
    "round_time": Doc("Pace of the robot's rounds while an epoch is agreed or allocated (s).",
                      _SECONDS),
    "round_timeout": Doc("An allocation round goes on without a roster member silent this "
                         "long (s); keep it at dropout_timeout, so that the round that goes on "
                         "drops the member and restarts the epoch.", _SECONDS),
    "dropout_timeout": Doc("Silence after which a robot leaves the roster and its tasks are "
                           "released (s).", _SECONDS),
    "heartbeat": Doc("Longest gap between two states of an idle robot (s); shorter than "
                     "dropout_timeout.", _SECONDS),
    "discovery_rounds": Doc("Rounds a robot listens after its first pose before it may "
                            "propose an epoch.", (0, INT_MAX)),
    "reallocate": Doc("Re-allocate every open task each epoch (false: keep routes, allocate "
                      "only what nobody holds)."),
    "objective": Doc("What epochs minimise: distance (summed route length, the paper), time "
                     "(summed priority x (finish - release)) or makespan (the latest "
                     "finish); every robot of the fleet must set the same."),
    "speed": Doc("This robot's driving speed (m/s), as its driver really drives; epochs "
                 "time its routes by it.", (1e-9, FLOAT_MAX)),
    "capabilities": Doc("What this robot can do, e.g. [lift, cold]: it is offered only the "
                        "tasks whose requires it holds all of.", array_of=str),
    "capacity": Doc("Most tasks this robot holds at once, the one in progress included "
                    "(0: unlimited).", (0, INT_MAX)),
    "delivery": Doc("at_most_once (a task is never done twice; under a partition a task may "
                    "wait, its status saying why) or at_least_once (no task waits on a silent "
                    "robot; a partition may have one done twice); the same on every robot "
                    "(docs/delivery.md)."),
    "fleet_size": Doc("Robots of the whole fleet, whose majority is at_most_once's quorum; "
                      "required with at_most_once.", (0, INT_MAX)),
    "max_message_bytes": _LIMITS["max_message_bytes"],
    "map": Doc("Travel costs and routes: empty for straight lines; 'topic' for the "
               "nav_msgs/OccupancyGrid on /map (transient local, as Nav2's map_server "
               "publishes it; the robot joins the fleet once one arrived, and a new one "
               "re-costs the open tasks in the next epoch); else a map_server YAML file."),
    "inflation_radius": Doc("Free cells within this distance of an obstacle block (m).",
                            (0.0, FLOAT_MAX)),
    "keystore": Doc("Keystore directory (gaca keystore create): seal states as robot/<id> "
                    "(a MAC per robot on the roster), take only states sealed by the robot "
                    "they name and tasks and cancels signed by a task source or the "
                    "coordinator; RViz goal poses cannot be signed and are dropped. Empty: "
                    "$GACA_KEYSTORE, else nothing is sealed or checked."),
})

def robot_profile(speed: float, capabilities: Sequence[str], capacity: int) -> Profile:
    """A fleet robot's profile from its ``speed``, ``capabilities`` and ``capacity``
    parameters (capacity 0: unlimited); a bad value is a ValueError naming it."""
    try:
        return Profile(*agent_fields({"speed": speed, "capabilities": list(capabilities),
                                      "capacity": capacity or None}, "fleet_robot",
                                     "parameters"))
    except WorldError as exc:
        raise ValueError(str(exc)) from None


def profile_parameters(profile: Profile) -> dict[str, Any]:
    """The ``fleet_robot`` parameters of ``profile`` (what the runner gives each robot)."""
    return {"speed": profile.speed, "capabilities": sorted(profile.capabilities),
            "capacity": profile.capacity or 0}


def fleet_options(exchange: bool) -> dict[str, bool]:
    """The epoch allocator's options of a fleet robot: the exchange phase only when set,
    so a robot without it builds its allocator as it always did."""
    return {"exchange": True} if exchange else {}


FLEET_SIM: tuple[Param, ...] = table("fleet_sim", {
    "scenario_file": Doc("Scenario JSON (robots' starts, speed, joins)."),
    "time_scale": Doc("Simulated seconds per wall-clock second.", (1e-3, 1e3)),
    "clock_rate": Doc("Clock messages (and motion steps) per wall-clock second.", (1.0, 1e4)),
    "pose_rate": Doc("Poses per simulated second and robot (arrivals at a route point are "
                     "published at once besides).", (1e-3, 1e4)),
    "stall_timeout": Doc("A robot whose state has not been heard for this long (s of ROS "
                         "time) holds still, as a robot whose computer hangs would stop.",
                         _SECONDS),
    "run_dir": Doc("Where robot processes' parameter files, logs and robots.json (label -> "
                   "pid) go; empty: the sim starts no robots."),
    "robot_parameters": Doc("JSON object of fleet robot parameters for the robot processes "
                            "the sim starts."),
    "robots_per_process": Doc("Initial robots per process (a robot the scenario kills gets "
                              "its own, and so does each joining robot).", (1, INT_MAX)),
    "start_margin": Doc("Wall seconds the scenario waits once every initial robot says (its "
                        "peers on /diagnostics) it hears every other one.",
                        (0.0, FLOAT_MAX)),
    "wait_timeout": Doc("Wall seconds to wait for every initial robot before the scenario "
                        "starts anyway.", _SECONDS),
})

FEEDER: tuple[Param, ...] = table("fleet_feeder", {
    "scenario_file": Doc("Scenario JSON whose tasks, kills and joins are played."),
    "cancel": Doc("Comma-separated TASK@TIME: cancel TASK at scenario time TIME."),
    "keystore": Doc("Keystore directory: sign tasks and cancels as task_source/0. Empty: "
                    "$GACA_KEYSTORE, else they go out unsigned."),
})

OBSERVER: tuple[Param, ...] = table("fleet_observer", {
    "scenario_file": Doc("Scenario JSON: which tasks and robots to expect."),
    "events_path": Doc("Where the observation (events, paths, counts) is written."),
    "bag_path": Doc("Record every fleet topic to this rosbag2 directory (MCAP); empty: no "
                    "bag."),
    "settle": Doc("Simulated seconds to keep observing after the last task is done.",
                  (0.0, FLOAT_MAX)),
    "deadline": Doc("Scenario time after which the run ends, done or not (0: none).",
                    (0.0, FLOAT_MAX)),
    "serve": Doc("Keep observing when every task is done (a serving fleet takes tasks "
                 "from outside until it is stopped)."),
    "ready_path": Doc("Written once the sim has started (every robot heard); empty: none."),
    "keystore": Doc("Keystore directory: count only tasks and cancels the robots take "
                    "(signed; no goal poses). Empty: $GACA_KEYSTORE, else all of them."),
})


def parse_cancels(text: str) -> list[tuple[str, float]]:
    """``t3@12.5,t7@40`` -> [(task, time), ...]; a bad entry is a ValueError naming it."""
    out = []
    for item in filter(None, (part.strip() for part in text.split(","))):
        task, sep, when = item.rpartition("@")
        try:
            if not sep or not task:
                raise ValueError(item)
            moment = float(when)
            if moment < 0:
                raise ValueError(item)
        except ValueError:
            raise ValueError(f"cancel: expected TASK@TIME with TIME >= 0, got {item!r}") \
                from None
        out.append((task, moment))
    return out
