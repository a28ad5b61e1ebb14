"""Launch the DPTracker node with config/dptracker.yaml (for a colcon install with launch_ros).

  ros2 launch dptracker_ros dptracker.launch.py image:=/camera/image_raw bag_path:=/data/run1
  ros2 launch dptracker_ros dptracker.launch.py namespace:=uav2 image:=/uav2/camera/image_raw
  ros2 launch dptracker_ros dptracker.launch.py autostart:=false   # then configure/activate via ~/change_state
  ros2 launch dptracker_ros dptracker.launch.py console:=true      # + the web console, URL on the screen

The compressed topic (subscribe_compressed) is <image>/compressed, as image_transport names it. The
default image topic is the bare node's: ``image`` in the node's namespace. ``camera_info`` defaults to
image_transport's sibling of the image topic (image:=/cam/image_raw: /cam/camera_info), as in the node.
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration, PythonExpression
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue

from dptracker_ros.topics import IMAGE_TOPIC
from launch import LaunchDescription


def generate_launch_description():
    default_params = os.path.join(get_package_share_directory('dptracker_ros'), 'config', 'dptracker.yaml')
    return LaunchDescription([
        DeclareLaunchArgument('namespace', default_value='', description='namespace of the node, e.g. uav1'),
        DeclareLaunchArgument('image', default_value=IMAGE_TOPIC,
                              description='camera image topic (relative: in the namespace, as the bare node)'),
        DeclareLaunchArgument('camera_info',
                              # '/cam/image_raw' -> '/cam/camera_info', 'image' -> 'camera_info' (relative)
                              default_value=PythonExpression(["'/'.join('", LaunchConfiguration('image'),
                                                              "'.split('/')[:-1] + ['camera_info'])"]),
                              description='sensor_msgs/CameraInfo topic; default: beside the image topic'),
        DeclareLaunchArgument('params_file', default_value=default_params, description='node parameters'),
        DeclareLaunchArgument('checkpoint', default_value='', description='weights; empty: bundled model'),
        DeclareLaunchArgument('bag_path', default_value='', description='record to this bag; empty: off'),
        DeclareLaunchArgument('autostart', default_value='true',
                              description='configure and activate at start; false: a lifecycle manager does'),
        DeclareLaunchArgument('console', default_value='false', description='also start dptracker-console'),
        DeclareLaunchArgument('console_port', default_value='8642', description='console TCP port on 127.0.0.1'),
        Node(
            package='dptracker_ros',
            executable='tracker_node',
            name='dptracker',
            namespace=LaunchConfiguration('namespace'),
            output='screen',
            parameters=[
                LaunchConfiguration('params_file'),
                {
                    'checkpoint': LaunchConfiguration('checkpoint'),
                    'bag_path': LaunchConfiguration('bag_path'),
                    'autostart': ParameterValue(LaunchConfiguration('autostart'), value_type=bool),
                },
            ],
            remappings=[('image', LaunchConfiguration('image')),
                        ('camera_info', LaunchConfiguration('camera_info'))],
        ),
        Node(
            package='dptracker_ros',
            executable='dptracker-console',
            name='dptracker_console',
            namespace=LaunchConfiguration('namespace'),   # it attaches to the dptracker of its namespace
            output='screen',
            arguments=['--port', LaunchConfiguration('console_port')],
            condition=IfCondition(LaunchConfiguration('console')),
        ),
    ])
