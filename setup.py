"""ament_python package `dptracker_ros`; also installable with `pip install -e .`.

Ships two Python packages: dptracker_core (model, tracker, evaluation and
training; no ROS imports) and dptracker_ros (the rclpy node).
"""
import os
from glob import glob

from setuptools import find_packages, setup

package_name = 'dptracker_ros'


def _data_files():
    """ament index marker, package.xml, launch files and config files."""
    entries = [
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ]
    for subdir, pattern in (('launch', 'launch/*.py'), ('config', 'config/*')):
        files = sorted(f for f in glob(pattern) if os.path.isfile(f))
        if files:
            entries.append((os.path.join('share', package_name, subdir), files))
    return entries


# Console scripts: add one line per executable, 'name = module:function'.
# Installed to lib/dptracker_ros/ by colcon (see setup.cfg) so `ros2 run` finds them.
# Only list modules that exist.
CONSOLE_SCRIPTS = [
    'dptracker-eval = dptracker_core.eval.cli:main',
    'dptracker-eval-bundled = dptracker_core.eval.bundled:main',
    'dptracker-node = dptracker_ros.node:main',
    'tracker_node = dptracker_ros.node:main',
    'dptracker-play = dptracker_ros.play:main',
    'dptracker-bag-report = dptracker_ros.bag_report:main',
    'dptracker-demo = dptracker_ros.demo.main:main',
    'dptracker-follow-target = dptracker_ros.demo.follow_controller:main',
    'dptracker-console = dptracker_ros.console.main:main',
    'dptracker-bench = dptracker_core.benchmark:main',
    'dptracker-export = dptracker_core.export.cli:main',
    'dptracker-params = dptracker_core.model.factory:main',
    'dptracker-train = dptracker_core.train.cli:main',
]

setup(
    name=package_name,
    version='0.1.0',
    description='ROS 2 Jazzy node tracking a target in a UAV camera stream with the DPTracker ViT model',
    license='Apache-2.0',
    maintainer='DPTracker maintainers',
    maintainer_email='dptracker@example.com',
    python_requires='>=3.10',
    packages=find_packages(
        include=['dptracker_core', 'dptracker_core.*', 'dptracker_ros', 'dptracker_ros.*']),
    # Bundled model weights, the traced graphs of T and B, the bundled model's exported default path
    # (dptracker_core/assets) and the console's page ship inside the packages.
    package_data={'dptracker_core': ['assets/*.pth', 'assets/*.gate.json', 'assets/traced/*.onnx',
                                     'assets/exports/*/*.tar.xz'],
                  'dptracker_ros': ['console/static/*']},
    data_files=_data_files(),
    install_requires=['setuptools'],
    zip_safe=True,
    entry_points={'console_scripts': CONSOLE_SCRIPTS},
)
