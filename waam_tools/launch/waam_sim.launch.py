"""Bring up the whole WAAM graph on a stock ROS 2 Jazzy install (`ros2 launch`).

    ros2 launch waam_tools waam_sim.launch.py                      # simulated cell
    ros2 launch waam_tools waam_sim.launch.py sim:=false           # real drivers
    ros2 launch waam_tools waam_sim.launch.py namespace:=cellA seed:=1 out:=runs/a

The same graph as `waam bringup` with the same options (`ros2 launch ... --show-args`
lists them): the processes, their command lines, the YAML files and what is set over them
come from `waam_tools.graph.launch_graph`, which bringup also uses. Each process runs
its installed console script, so only `launch` is needed (not `launch_ros`). Every node is
essential: when any process exits, the launch shuts down (SIGINT to the others; the power
source and the sequencer turn the arc off and abort the build goal on their way out).
"""
from launch import LaunchDescription
from launch.actions import (DeclareLaunchArgument, EmitEvent, ExecuteProcess, LogInfo,
                            OpaqueFunction, RegisterEventHandler)
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration

from waam_tools.graph import describe_overrides, launch_graph, LAUNCH_ARGUMENTS


def _processes(context):
    graph = launch_graph({name: LaunchConfiguration(name).perform(context)
                          for name in LAUNCH_ARGUMENTS})
    actions = [LogInfo(msg=describe_overrides(graph.overrides))]
    for name, cmd in graph.commands().items():
        proc = ExecuteProcess(cmd=cmd, name=name, output='screen', env=graph.env,
                              sigterm_timeout='5', sigkill_timeout='5')
        actions += [proc, RegisterEventHandler(OnProcessExit(
            target_action=proc,
            on_exit=[LogInfo(msg='%s exited: stopping the graph' % name),
                     EmitEvent(event=Shutdown(reason='%s exited' % name))]))]
    return actions


def generate_launch_description():
    return LaunchDescription(
        [DeclareLaunchArgument(name, default_value=default, description=text)
         for name, (default, text) in LAUNCH_ARGUMENTS.items()]
        + [OpaqueFunction(function=_processes)])
