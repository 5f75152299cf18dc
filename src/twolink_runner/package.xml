<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>twolink_runner</name>
  <version>0.1.0</version>
  <description>The graph harness as a library: start the nodes as processes (any arrangement), supervise and stop them, watch them from a probe, and run the experiments. The CLI, the tests and the benchmarks import it.</description>
  <maintainer email="twolink-dev@example.org">twolink developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>twolink_core</exec_depend>
  <exec_depend>twolink_ros</exec_depend>
  <exec_depend>twolink_bag</exec_depend>
  <exec_depend>twolink_analysis</exec_depend>
  <exec_depend>twolink_bringup</exec_depend>
  <exec_depend>twolink_hardware</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
