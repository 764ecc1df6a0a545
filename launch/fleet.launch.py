"""Launch a whole fleet: oracle, robots and coordinator; the launch ends with the coordinator.

    ros2 launch gaca_ros fleet.launch.py robots:=20 robots_per_process:=5 \
        protocol:=paper sizes:=20 per_size:=5 algorithms:=gaca,cbba-minsum

Which processes start with which parameters is decided by tested Python
(``gaca_ros.ros.runner.launch_args.nodes_from_launch_arguments``), the same description the
scripted ``gaca experiment --transport ros`` uses; this file only declares the arguments and maps the
description onto launch actions. Every node gets its ``config/*.yaml`` (the very file its
declared defaults come from) and then the fleet's values for it. Isolate DDS yourself when needed (e.g. run inside
``unshare -n`` or set ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and a ROS_DOMAIN_ID).
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, OpaqueFunction, RegisterEventHandler
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from gaca_ros.ros.runner.launch_args import launch_arguments, nodes_from_launch_arguments
from gaca_ros.ros.protocol.params import config_files


def _fleet(context):
    values = {arg.name: LaunchConfiguration(arg.name).perform(context)
              for arg in launch_arguments()}
    actions = []
    for spec in nodes_from_launch_arguments(values):
        node = Node(package="gaca_ros", executable=spec.executable,
                    parameters=[*map(str, config_files(spec.executable)), dict(spec.parameters)], output="screen", emulate_tty=True)
        actions.append(node)
        if spec.executable == "coordinator":
            actions.append(RegisterEventHandler(OnProcessExit(
                target_action=node,
                on_exit=[EmitEvent(event=Shutdown(reason="the coordinator finished"))])))
    return actions


def generate_launch_description():
    return LaunchDescription([
        *(DeclareLaunchArgument(arg.name, default_value=arg.default,
                                description=arg.description)
          for arg in launch_arguments()),
        OpaqueFunction(function=_fleet),
    ])
