<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>twolink_hardware</name>
  <version>0.1.0</version>
  <description>The real arm's side: the firmware core loaded on the host (ctypes), the virtual microcontroller (twolink mcu-sim) and the serial port handling of the driver bridge.</description>
  <maintainer email="twolink-dev@example.org">twolink developers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>twolink_core</exec_depend>
  <!-- pyserial and cobs come from PyPI (requirements/runtime.txt) -->
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
