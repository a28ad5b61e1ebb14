"""Launch the DPTracker node with config/dptracker.yaml (for a colcon install with launch_ros).

  ros2 launch dptracker_ros dptracker.launch.py image:=/camera/image_raw bag_path:=/data/run1
  ros2 launch dptracker_ros dptracker.launch.py console:=true      # + the web console, URL in the log
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def generate_launch_description():
    default_params = os.path.join(get_package_share_directory('dptracker_ros'), 'config', 'dptracker.yaml')
    return LaunchDescription([
        DeclareLaunchArgument('image', default_value='/camera/image_raw', description='camera image topic'),
        DeclareLaunchArgument('params_file', default_value=default_params, description='node parameters'),
        DeclareLaunchArgument('checkpoint', default_value='', description='weights; empty: bundled model'),
        DeclareLaunchArgument('bag_path', default_value='', description='record to this bag; empty: off'),
        DeclareLaunchArgument('console', default_value='false', description='also start dptracker-console'),
        DeclareLaunchArgument('console_port', default_value='8642', description='console TCP port on 127.0.0.1'),
        Node(
            package='dptracker_ros',
            executable='tracker_node',
            name='dptracker',
            output='screen',
            parameters=[
                LaunchConfiguration('params_file'),
                {
                    'checkpoint': LaunchConfiguration('checkpoint'),
                    'bag_path': LaunchConfiguration('bag_path'),
                },
            ],
            remappings=[
                ('image', LaunchConfiguration('image')),
                ('image/compressed', [LaunchConfiguration('image'), '/compressed']),
            ],
        ),
        Node(
            package='dptracker_ros',
            executable='dptracker-console',
            name='dptracker_console',
            output='screen',
            arguments=['--port', LaunchConfiguration('console_port')],
            condition=IfCondition(LaunchConfiguration('console')),
        ),
    ])
