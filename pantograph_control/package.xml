<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>pantograph_control</name>
  <version>0.1.0</version>
  <description>Model analysis and controller/observer design, observers, controllers and MPC, identification, the observer and controller nodes, recording, analysis and bringup.</description>
  <maintainer email="pantograph@example.org">Pantograph stack maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>pantograph_msgs</exec_depend>
  <build_depend>pantograph_common</build_depend>  <!-- the kernels' shared C header -->
  <exec_depend>pantograph_common</exec_depend>
  <exec_depend>pantograph_kinematics</exec_depend>
  <exec_depend>pantograph_sim</exec_depend>
  <exec_depend>pantograph_driver</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
