<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>apc_common</name>
  <version>0.1.0</version>
  <description>What the APC simulator and controller share: robot definition, observation builder, message conversions, node runtime.</description>
  <maintainer email="apc@example.com">APC maintainers</maintainer>
  <license>Apache-2.0</license>

  <!-- numpy is pip-managed (requirements.lock / pip install), not a rosdep key. -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
