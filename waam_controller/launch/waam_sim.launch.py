"""Bring up the whole WAAM graph on a stock ROS 2 Jazzy install (`ros2 launch`).

    ros2 launch waam_controller waam_sim.launch.py            # simulated cell
    ros2 launch waam_controller waam_sim.launch.py sim:=false # real drivers provide the topics

The same node set and YAML files as `waam bringup` (waam_controller/graph.py).
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def _cfg(package, name):
    return os.path.join(get_package_share_directory(package), 'config', name)


def generate_launch_description():
    sim = LaunchConfiguration('sim')
    cell = Node(package='waam_sim_hw', executable='cell_sim', output='screen',
                condition=IfCondition(sim),
                parameters=[_cfg('waam_sim_hw', 'cell_sim.yaml'),
                            _cfg('waam_sim_hw', 'robot_streaming.yaml'),
                            _cfg('waam_sim_hw', 'wire_feed_driver.yaml'),
                            _cfg('waam_sim_hw', 'power_source.yaml'),
                            _cfg('waam_scanner', 'line_scanner.yaml')])
    nodes = [
        Node(package='waam_scanner', executable='profile_processor', output='screen',
             parameters=[_cfg('waam_scanner', 'profile_processor.yaml'),
                         {'reliable_input': sim}]),
        Node(package='waam_model', executable='rnn_prediction', output='screen',
             parameters=[_cfg('waam_model', 'rnn_prediction.yaml')]),
        Node(package='waam_model', executable='model_adapter', output='screen',
             parameters=[_cfg('waam_model', 'model_adapter.yaml')]),
        Node(package='waam_controller', executable='geometry_controller', output='screen',
             parameters=[_cfg('waam_controller', 'geometry_controller.yaml')]),
        Node(package='waam_controller', executable='build_sequencer', output='screen',
             parameters=[_cfg('waam_controller', 'build_sequencer.yaml')]),
    ]
    return LaunchDescription([
        DeclareLaunchArgument('sim', default_value='true',
                              description='start the simulated cell (cell_sim)'),
        cell] + nodes)
