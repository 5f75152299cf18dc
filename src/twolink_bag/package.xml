<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>twolink_bag</name>
  <version>0.1.0</version>
  <description>Recorder node writing rosbag2 (MCAP) bags with rosbags, bag reading for analysis, and recovery of killed bags.</description>
  <maintainer email="twolink-dev@example.org">twolink developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>twolink_core</exec_depend>
  <exec_depend>twolink_ros</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-zstandard</exec_depend>
  <!-- rosbags comes from PyPI (requirements/runtime.txt) -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
