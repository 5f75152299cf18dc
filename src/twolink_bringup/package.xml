<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>twolink_bringup</name>
  <version>0.1.0</version>
  <description>Launch description, the parameter file and the node container of the twolink graph.</description>
  <maintainer email="twolink-dev@example.org">twolink developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>twolink_plant</exec_depend>
  <exec_depend>twolink_control</exec_depend>
  <exec_depend>twolink_trajectory</exec_depend>
  <exec_depend>twolink_bag</exec_depend>
  <exec_depend>twolink_core</exec_depend>
  <exec_depend>twolink_ros</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>launch_xml</exec_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
