<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>pantograph_sim</name>
  <version>0.1.0</version>
  <description>Pantograph plant model (motors, delay, dead zone, saturation, quantisation, noise, disturbances) and the simulator backend of the servo driver.</description>
  <maintainer email="pantograph@example.org">Pantograph stack maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>pantograph_msgs</exec_depend>
  <build_depend>pantograph_common</build_depend>  <!-- the kernels' shared C header -->
  <exec_depend>pantograph_common</exec_depend>
  <exec_depend>pantograph_driver</exec_depend>
  <exec_depend>pantograph_kinematics</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
