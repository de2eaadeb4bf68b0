<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>pantograph_common</name>
  <version>0.1.0</version>
  <description>What every pantograph package may depend on: the lab report's constants, the plant model of the two SRV02 joints (continuous and delayed-ZOH discrete), the pure closed-loop core (no ROS import), and the nodes' shared ROS plumbing (QoS, spinning, loop health, parameter schemas, CDR codecs).</description>
  <maintainer email="pantograph@example.org">Pantograph stack maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
