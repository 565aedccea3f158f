<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>apc_controller</name>
  <version>0.1.0</version>
  <description>Learning-based adaptive propulsion controller node (legs + thrusters) of the APC stack.</description>
  <maintainer email="apc@example.com">APC maintainers</maintainer>
  <license>Apache-2.0</license>

  <!-- numpy, torch, rsl-rl-lib, safetensors are pip-managed (requirements.lock / pip install). -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>apc_msgs</exec_depend>
  <exec_depend>apc_common</exec_depend>
  <!-- Training and evaluation (learning/, evaluation/) also import apc_sim; apc_node does not. -->
  <test_depend>apc_sim</test_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
