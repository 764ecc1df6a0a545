"""Launch a fleet in fleet mode: one robot per namespace, on a simulated fleet or your own.

    ros2 launch gaca_ros fleet_mode.launch.py scenario:=s.json time_scale:=10
    ros2 launch gaca_ros fleet_mode.launch.py robots:=3 sim:=false use_sim_time:=false

With ``sim:=true`` (default) the simulated fleet (``fleet_sim``: point robots, ``/clock``)
and the task feeder play ``scenario``; its robots are launched here, one process each in
namespace ``/robot_<id>`` (Nav2's multi-robot convention). With ``sim:=false`` only robots
``0..robots-1`` start: give them poses on ``/robot_<id>/pose`` (or set ``pose_topic`` and
``pose_type`` in a parameter file, e.g. ``amcl_pose`` / ``pose_with_covariance``) and tasks
on ``/fleet/tasks`` or RViz's "2D Goal Pose" (``/goal_pose``). No coordinator is needed.
``gaca fleet`` runs the same with isolation, observation and teardown (docs/fleet_mode.md).
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

ARGUMENTS = (
    ("scenario", "", "Scenario JSON for the simulated fleet and the feeder (sim:=true)."),
    ("sim", "true", "Start the simulated fleet and the task feeder."),
    ("robots", "0", "Robots 0..N-1 to start when sim:=false."),
    ("time_scale", "10.0", "Simulated seconds per wall second (sim:=true)."),
    ("use_sim_time", "true", "Robots on /clock (set false with a real fleet)."),
    ("algorithm", "gaca", "Allocator of each epoch: gaca or cbba."),
    ("exchange", "false", "Every robot runs the exchange phase after each epoch's auction."),
    ("delivery", "at_most_once", "at_most_once or at_least_once (docs/delivery.md); the "
     "quorum is a majority of the robots launched here."),
)


def _fleet(context):
    value = {name: LaunchConfiguration(name).perform(context) for name, _, _ in ARGUMENTS}
    sim = value["sim"].lower() == "true"
    sim_time = value["use_sim_time"].lower() == "true"
    if sim:
        from gaca_ros.core.online.scenario import load_scenario

        scenario = load_scenario(value["scenario"])
        ids = [r for r, _ in scenario.robots] + [j.robot for j in scenario.joins]
    else:
        ids = list(range(int(value["robots"])))
    actions = [Node(package="gaca_ros", executable="fleet_robot", namespace=f"robot_{i}",
                    parameters=[{"robot_id": i, "use_sim_time": sim_time,
                                 "algorithm": value["algorithm"],
                                 "exchange": value["exchange"].lower() == "true",
                                 "delivery": value["delivery"], "fleet_size": len(ids)}],
                    output="screen", emulate_tty=True) for i in ids]
    if sim:
        actions.append(Node(package="gaca_ros", executable="fleet_sim", output="screen",
                            parameters=[{"scenario_file": value["scenario"],
                                         "time_scale": float(value["time_scale"])}]))
        actions.append(Node(package="gaca_ros", executable="task_feeder", output="screen",
                            parameters=[{"scenario_file": value["scenario"],
                                         "use_sim_time": True}]))
    return actions


def generate_launch_description():
    return LaunchDescription([
        *(DeclareLaunchArgument(name, default_value=default, description=text)
          for name, default, text in ARGUMENTS),
        OpaqueFunction(function=_fleet),
    ])
