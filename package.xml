<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>dptracker_ros</name>
  <version>0.1.0</version>
  <description>ROS 2 node tracking a target in a UAV camera stream with the DPTracker ViT model.</description>
  <maintainer email="dptracker@example.com">DPTracker maintainers</maintainer>
  <license>Apache-2.0</license>

  <!-- One key per third-party import of dptracker_ros, dptracker_core and launch/ (test/test_package_xml.py). -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>dptracker_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-opencv</exec_depend>
  <exec_depend>python3-pil</exec_depend>
  <exec_depend>python3-torch</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>
  <!-- Optional inference backend, installed by rosdep only with DPTRACKER_BACKENDS=all set.
       OpenVINO (the other one), NNCF (its int8 quantizer) and the ONNX exporter's onnxscript have no rosdep
       key: pip install openvino nncf onnxscript. -->
  <exec_depend condition="$DPTRACKER_BACKENDS == all">python3-onnxruntime-pip</exec_depend>
  <exec_depend>python3-aiohttp</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-selenium</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
