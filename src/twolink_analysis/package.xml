<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>twolink_analysis</name>
  <version>0.1.0</version>
  <description>Analysis of twolink runs: fast bag reading into numpy, metrics, friction identification fit, plots and reports.</description>
  <maintainer email="twolink-dev@example.org">twolink developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>twolink_core</exec_depend>
  <exec_depend>twolink_bag</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
